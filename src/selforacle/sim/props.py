"""Low-poly prop models (trees, pines, bushes, rocks, poles, signs), guard rails and the sky dome, in NumPy.

Each kind is a template of faces in a unit frame; all instances of a kind are placed at once by broadcasting
(scale, yaw, translation), so thousands of props cost a few milliseconds to build.
"""

from __future__ import annotations

import numpy as np

from selforacle.sim.meshes import MATERIALS, Mesh, _vertices
from selforacle.sim.scenery import PROP_KINDS, Props, Scenery
from selforacle.sim.tracks import Track


def _prism(sides: int, r: float, h: float, z0: float = 0.0, top: float | None = None, cap: bool = False) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, sides + 1)
    rt = r if top is None else top
    tris = []
    for i in range(sides):
        p0 = [r * np.cos(a[i]), r * np.sin(a[i]), z0]
        p1 = [r * np.cos(a[i + 1]), r * np.sin(a[i + 1]), z0]
        q0 = [rt * np.cos(a[i]), rt * np.sin(a[i]), z0 + h]
        q1 = [rt * np.cos(a[i + 1]), rt * np.sin(a[i + 1]), z0 + h]
        tris += [p0, p1, q1] if rt == 0 else [p0, p1, q1, p0, q1, q0]
        if cap and rt > 0:
            tris += [[0, 0, z0 + h], q0, q1]
    return np.asarray(tris, dtype=np.float64)


def _icosahedron() -> np.ndarray:
    t = (1 + 5 ** 0.5) / 2
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
                  [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], dtype=np.float64)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    f = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6],
         [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
         [8, 6, 7], [9, 8, 1]]
    return v[np.asarray(f)].reshape(-1, 3)


def _box(sx: float, sy: float, sz: float, z0: float) -> np.ndarray:
    x, y = sx / 2, sy / 2
    c = np.array([[-x, -y, 0], [x, -y, 0], [x, y, 0], [-x, y, 0], [-x, -y, 1], [x, -y, 1], [x, y, 1], [-x, y, 1]],
                 dtype=np.float64)
    c[:, 2] = z0 + c[:, 2] * sz
    quads = [[0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7], [4, 5, 6, 7]]
    return np.asarray([[c[q[0]], c[q[1]], c[q[2]], c[q[0]], c[q[2]], c[q[3]]] for q in quads]).reshape(-1, 3)


def _blob(sx: float, sy: float, sz: float, z0: float) -> np.ndarray:
    return _icosahedron() * np.array([sx, sy, sz]) + np.array([0, 0, z0])


Part = tuple[np.ndarray, tuple[float, float, float], str]  # triangle soup, colour, scaling mode


def _templates() -> dict[str, list[Part]]:
    """Templates per kind; modes: 'h' scaled by height, 'rrh' by (radius, radius, height), 'rock' anisotropic,
    'fixed' metres, 'top' metres on top of the height."""
    return {
        "tree": [(_prism(6, 0.035, 0.45), (0.36, 0.25, 0.15), "h"), (_blob(0.3, 0.3, 0.36, 0.66), (0.2, 0.45, 0.16), "h")],
        "pine": [(_prism(5, 0.03, 0.25), (0.3, 0.2, 0.12), "h"),
                 (_prism(8, 0.26, 0.45, 0.15, 0.0), (0.1, 0.3, 0.14), "h"),
                 (_prism(8, 0.18, 0.45, 0.52, 0.0), (0.12, 0.34, 0.16), "h")],
        "bush": [(_blob(1.0, 1.0, 0.5, 0.3), (0.22, 0.42, 0.14), "rrh")],
        "rock": [(_blob(1.0, 1.0, 0.55, 0.15), (0.5, 0.48, 0.45), "rock")],
        "pole": [(_prism(6, 1.0, 1.0), (0.55, 0.56, 0.58), "rrh"), (_box(0.3, 1.4, 0.12, -0.1), (0.3, 0.3, 0.32), "top")],
        "sign": [(_prism(4, 0.05, 1.6), (0.6, 0.6, 0.62), "fixed"),
                 (_box(0.06, 1.1, 0.8, 1.5), (0.98, 0.78, 0.05), "fixed")],
    }


def _face_normals(tris: np.ndarray) -> np.ndarray:
    a, b, c = tris[..., 0, :], tris[..., 1, :], tris[..., 2, :]
    n = np.cross(b - a, c - a)
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-9)
    return np.repeat(n[..., None, :], 3, axis=-2)


_SCALES = {"h": "hhh", "rrh": "rrh", "rock": "RSh", "fixed": "111", "top": "111"}
#: Modes whose parts are welded and smooth-shaded (shared vertices: about 4x fewer to shade).
SMOOTH = frozenset({"h", "rrh", "rock"})


def _scale(mode: str, h: np.ndarray, r: np.ndarray, shade: np.ndarray) -> np.ndarray:
    ones = np.ones_like(h)
    pick = {"h": h, "r": r, "R": r * 1.3, "S": r * 1.1 * shade, "1": ones}
    return np.stack([pick[c] for c in _SCALES[mode]], axis=1)


def _weld(soup: np.ndarray, smooth: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices, normals, faces) of a template: shared vertices with averaged normals when `smooth`."""
    tris = soup.reshape(-1, 3, 3)
    face_n = _face_normals(tris).reshape(-1, 3)
    if not smooth:
        return soup, face_n, np.arange(len(soup)).reshape(-1, 3)
    verts, inverse = np.unique(np.round(soup, 9), axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    normals = np.zeros_like(verts)
    np.add.at(normals, inverse, face_n)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-9)
    return verts, normals, inverse.reshape(-1, 3)


def props_mesh(props: Props, track: Track) -> Mesh:
    """All props as one mesh (grouped later into tiles by the renderer)."""
    parts = []
    templates = _templates()
    for code, kind in enumerate(PROP_KINDS):
        sel = np.flatnonzero(props.kind == code)
        if kind not in templates or not len(sel):
            continue
        h, r, shade = props.height[sel], props.radius[sel], props.shade[sel]
        yaw = props.yaw[sel].copy()
        if kind in ("sign", "pole"):  # face the road
            _, idx = track.distance_to_road(np.stack([props.x[sel], props.y[sel]], axis=1))
            yaw = track.yaw[idx]
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        for soup, colour, mode in templates[kind]:
            verts, normals, faces = _weld(soup, mode in SMOOTH)
            scale = _scale(mode, h, r, shade)[:, None, :]
            local = verts[None] * scale
            if mode == "top":
                local[..., 2] += h[:, None]
            nrm = normals[None] / scale  # inverse-transpose of the scaling
            nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
            world = np.empty_like(local)
            world[..., 0] = local[..., 0] * c - local[..., 1] * s + props.x[sel][:, None]
            world[..., 1] = local[..., 0] * s + local[..., 1] * c + props.y[sel][:, None]
            world[..., 2] = local[..., 2] + props.z[sel][:, None]
            wn = np.stack([nrm[..., 0] * c - nrm[..., 1] * s, nrm[..., 0] * s + nrm[..., 1] * c, nrm[..., 2]], -1)
            col = np.repeat(np.clip(np.asarray(colour)[None, :] * shade[:, None], 0, 1), len(verts), axis=0)
            tris = (faces[None] + (np.arange(len(sel)) * len(verts))[:, None, None]).reshape(-1, 3)
            parts.append(Mesh(_vertices(world.reshape(-1, 3), wn.reshape(-1, 3), col, MATERIALS["prop"]),
                              tris.astype(np.uint32)))
    return Mesh.concat(parts)


def barrier_mesh(scenery: Scenery) -> Mesh:
    """Guard rails: a 0.35 m metal band at 0.45-0.8 m (2 m segments) on posts every 4 m, along each polyline."""
    parts = []
    for full in scenery.barriers:
        rail = full[::4] if len(full) % 4 == 1 else np.vstack([full[::4], full[-1:]])
        a, b = rail[:-1], rail[1:]
        lo, hi = np.array([0, 0, 0.45]), np.array([0, 0, 0.8])
        quad = np.stack([a + lo, b + lo, b + hi, a + lo, b + hi, a + hi], axis=1).reshape(-1, 3)
        d = b[:, :2] - a[:, :2]
        n = np.column_stack([-d[:, 1], d[:, 0], np.zeros(len(d))])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
        normal = np.repeat(n, 6, axis=0)
        col = np.tile([0.72, 0.73, 0.75], (len(quad), 1))
        parts.append(Mesh(_vertices(quad, normal, col, MATERIALS["prop"]),
                          np.arange(len(quad), dtype=np.uint32).reshape(-1, 3)))
        posts = rail[:-1:2]
        box = _box(0.15, 0.15, 0.8, -0.2)
        world = box[None] + posts[:, None, :]
        tris = world.reshape(len(posts), -1, 3, 3)
        pos = world.reshape(-1, 3)
        col = np.tile([0.35, 0.33, 0.3], (len(pos), 1))
        parts.append(Mesh(_vertices(pos, _face_normals(tris).reshape(-1, 3), col, MATERIALS["prop"]),
                          np.arange(len(pos), dtype=np.uint32).reshape(-1, 3)))
    return Mesh.concat(parts)


def sky_dome(radius: float = 320.0, rings: int = 8, segments: int = 24) -> Mesh:
    """A dome from 20 degrees below the horizon to the zenith, centred on the origin (it follows the car)."""
    el = np.radians(np.linspace(-20, 90, rings + 1))
    az = np.linspace(0, 2 * np.pi, segments + 1)
    E, A = np.meshgrid(el, az, indexing="ij")
    pos = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1).reshape(-1, 3) * radius
    w = segments + 1
    r, c = np.meshgrid(np.arange(rings), np.arange(segments), indexing="ij")
    a = (r * w + c).ravel().astype(np.uint32)
    tris = np.concatenate([np.stack([a, a + w, a + w + 1], 1), np.stack([a, a + w + 1, a + 1], 1)])
    verts = _vertices(pos, -pos / radius, np.ones((len(pos), 3)), MATERIALS["sky"])
    return Mesh(verts, tris.astype(np.uint32))
