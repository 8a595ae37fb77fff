"""Procedural triangle meshes of a track's scene in NumPy (no Panda3D): road, markings, curbs, terrain, props, sky.

A `Mesh` holds interleaved float32 vertices (position 3, normal 3, colour 4, texcoord 2) and uint32 triangles.
The texcoord's u is a material id the shader uses for surface effects (see MATERIALS).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from selforacle.sim.scenery import Scenery
from selforacle.sim.tracks import CURB_WIDTH, HALF_WIDTH, Track

#: Material ids stored in texcoord u.
MATERIALS: dict[str, int] = {"ground": 0, "road": 1, "marking": 2, "water": 3, "sky": 4, "curb": 5, "prop": 6}
#: Edge line width [m], centre dash length and gap [m].
LINE_WIDTH, DASH, GAP = 0.18, 3.0, 6.0


@dataclass
class Mesh:
    """Vertices (N, 12) float32 and triangles (M, 3) uint32."""

    vertices: np.ndarray
    triangles: np.ndarray

    @staticmethod
    def empty() -> Mesh:
        return Mesh(np.zeros((0, 12), np.float32), np.zeros((0, 3), np.uint32))

    @staticmethod
    def concat(meshes: list[Mesh]) -> Mesh:
        """Merge meshes into one (re-indexing the triangles)."""
        meshes = [m for m in meshes if len(m.triangles)]
        if not meshes:
            return Mesh.empty()
        offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
        verts = np.concatenate([m.vertices for m in meshes])
        tris = np.concatenate([m.triangles + np.uint32(o) for m, o in zip(meshes, offsets, strict=True)])
        return Mesh(verts.astype(np.float32), tris.astype(np.uint32))


def _vertices(pos: np.ndarray, normal: np.ndarray, colour: np.ndarray, material: int) -> np.ndarray:
    n = len(pos)
    out = np.zeros((n, 12), np.float32)
    out[:, 0:3] = pos
    out[:, 3:6] = normal
    out[:, 6:9] = colour
    out[:, 9] = 1.0
    out[:, 10] = material
    return out


def _jitter(rng: np.random.Generator, colour: tuple[float, float, float], n: int, amount: float) -> np.ndarray:
    base = np.asarray(colour, dtype=np.float32)
    return np.clip(base * (1 + rng.uniform(-amount, amount, (n, 1))), 0, 1).astype(np.float32)


def ribbon(track: Track, lo: float, hi: float, dz: float, colour: np.ndarray | tuple[float, float, float],
           material: int, *, mask: np.ndarray | None = None, dz_outer: float | None = None, stride: int = 4) -> Mesh:
    """A strip between lateral offsets lo < hi [m] along the whole loop, as separate quads (so colours can vary).

    Quads join every `stride`-th sample; `mask` (N,) keeps only the quads starting where it is True; `colour`
    may be per sample (N, 3).
    """
    n = len(track)
    idx = np.arange(0, n, stride)
    if mask is not None:
        idx = idx[mask[idx]]
    j = np.minimum(idx + stride, n) % n
    z0, z1 = dz, dz if dz_outer is None else dz_outer
    corners = []
    for k in (idx, j):
        c, nrm, z = track.xy[k], track.normal[k], track.z[k]
        a = np.column_stack([c + nrm * lo, z + (z1 if lo < 0 and dz_outer is not None else z0)])
        b = np.column_stack([c + nrm * hi, z + (z1 if hi > 0 and dz_outer is not None else z0)])
        corners += [a, b]
    pos = np.stack(corners, axis=1).reshape(-1, 3)  # per quad: a_i, b_i, a_j, b_j
    col = np.asarray(colour, dtype=np.float32)
    col = np.repeat(col[idx] if col.ndim == 2 else col[None, :].repeat(len(idx), 0), 4, axis=0)
    normal = np.tile([0.0, 0.0, 1.0], (len(pos), 1))
    base = np.arange(len(idx), dtype=np.uint32)[:, None] * 4
    # a_i(0) b_i(1) a_j(2) b_j(3); counter-clockwise seen from above when lo < hi and the normal points left
    tris = np.concatenate([base + np.array([0, 2, 1], np.uint32), base + np.array([1, 2, 3], np.uint32)])
    return Mesh(_vertices(pos, normal, col, material), tris)


def strip(track: Track, lo: float, hi: float, dz: float, colour: np.ndarray | tuple[float, float, float],
          material: int, *, stride: int = 4, dz_outer: float | None = None) -> Mesh:
    """Like `ribbon` over the whole loop, but consecutive quads share their vertices (half as many to shade)."""
    n = len(track)
    idx = np.arange(0, n, stride)
    m = len(idx)
    c, nrm, z = track.xy[idx], track.normal[idx], track.z[idx]
    z_lo = z + (dz_outer if dz_outer is not None and lo < 0 else dz)
    z_hi = z + (dz_outer if dz_outer is not None and hi > 0 else dz)
    a = np.column_stack([c + nrm * lo, z_lo])
    b = np.column_stack([c + nrm * hi, z_hi])
    pos = np.stack([a, b], axis=1).reshape(-1, 3)  # a_k = 2k, b_k = 2k + 1
    col = np.asarray(colour, dtype=np.float32)
    col = np.repeat(col[idx] if col.ndim == 2 else col[None, :].repeat(m, 0), 2, axis=0)
    k = np.arange(m, dtype=np.uint32)
    k1 = (k + 1) % m
    tris = np.concatenate([np.stack([2 * k, 2 * k1, 2 * k + 1], 1), np.stack([2 * k + 1, 2 * k1, 2 * k1 + 1], 1)])
    normal = np.tile([0.0, 0.0, 1.0], (len(pos), 1))
    return Mesh(_vertices(pos, normal, col, material), tris.astype(np.uint32))


def road_meshes(track: Track, palette: dict[str, tuple[float, float, float]], rng: np.random.Generator) -> Mesh:
    """Asphalt, edge lines, dashed centre line, red/white curbs and gravel shoulders."""
    n = len(track)
    hw = HALF_WIDTH
    asphalt = _jitter(rng, palette["asphalt"], n, 0.06)
    parts = [strip(track, -hw, hw, 0.0, asphalt, MATERIALS["road"])]
    white = (0.92, 0.92, 0.9)
    for side in (-1, 1):
        lo, hi = sorted((side * (hw - 0.25), side * (hw - 0.25 - LINE_WIDTH)))
        parts.append(strip(track, lo, hi, 0.03, white, MATERIALS["marking"]))
    per = track.length / n
    dash_len, period = int(round(DASH / per)), int(round((DASH + GAP) / per))
    dash = np.arange(n) % period == 0  # one quad per dash
    parts.append(ribbon(track, -0.08, 0.08, 0.03, (0.95, 0.8, 0.2), MATERIALS["marking"], mask=dash,
                        stride=dash_len))
    stripe = ((np.arange(n) // 4) % 2).astype(bool)  # 2 m red, 2 m white: one quad each
    curb = np.where(stripe[:, None], np.array([[0.8, 0.12, 0.1]]), np.array([[0.93, 0.93, 0.93]]))
    for side in (-1, 1):
        lo, hi = sorted((side * hw, side * (hw + CURB_WIDTH)))
        parts.append(ribbon(track, lo, hi, 0.04, curb, MATERIALS["curb"]))
    shoulder = _jitter(rng, palette["shoulder"], n, 0.1)
    outer = hw + CURB_WIDTH
    parts.append(strip(track, outer, outer + 2.6, 0.0, shoulder, MATERIALS["ground"], dz_outer=-0.36))
    parts.append(strip(track, -outer - 2.6, -outer, 0.0, shoulder, MATERIALS["ground"], dz_outer=-0.36))
    return Mesh.concat(parts)


def terrain_tiles(scenery: Scenery, palette: dict[str, tuple[float, float, float]], rng: np.random.Generator,
                  cells: int = 16) -> list[Mesh]:
    """The height field cut into tiles of `cells` x `cells` quads, coloured by zone, with per-vertex noise."""
    X, Y, H, D, S = scenery.grid_x, scenery.grid_y, scenery.height, scenery.distance, scenery.side
    gy, gx = np.gradient(H, Y[:, 0], X[0, :])
    normal = np.stack([-gx, -gy, np.ones_like(H)], axis=-1)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    colour = _terrain_colours(scenery, palette, H, D, S, normal[..., 2], rng)
    ny, nx = H.shape
    tiles = []
    for y0 in range(0, ny - 1, cells):
        for x0 in range(0, nx - 1, cells):
            y1, x1 = min(y0 + cells, ny - 1), min(x0 + cells, nx - 1)
            sl = (slice(y0, y1 + 1), slice(x0, x1 + 1))
            h, w = y1 - y0 + 1, x1 - x0 + 1
            pos = np.stack([X[sl], Y[sl], H[sl]], axis=-1).reshape(-1, 3)
            verts = _vertices(pos, normal[sl].reshape(-1, 3), colour[sl].reshape(-1, 3), MATERIALS["ground"])
            r, c = np.meshgrid(np.arange(h - 1), np.arange(w - 1), indexing="ij")
            a = (r * w + c).ravel().astype(np.uint32)
            tris = np.concatenate([np.stack([a, a + 1, a + w + 1], 1), np.stack([a, a + w + 1, a + w], 1)])
            tiles.append(Mesh(verts, tris.astype(np.uint32)))
    return tiles


def _terrain_colours(scenery: Scenery, palette: dict[str, tuple[float, float, float]], H: np.ndarray,
                     D: np.ndarray, S: np.ndarray, up: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    grass = np.asarray(palette["grass"], np.float32)
    other = np.asarray(palette["ground2"], np.float32)
    near = np.asarray(palette["shoulder"], np.float32)
    steep = np.clip((0.92 - up) / 0.3, 0, 1)[..., None]
    col = grass * (1 - steep) + other * steep
    if scenery.water_level is not None:
        sand = np.clip((scenery.water_level + 1.6 - H) / 1.2, 0, 1)[..., None] * (S > 0)[..., None]
        col = col * (1 - sand) + np.asarray(palette["sand"], np.float32) * sand
    close = np.clip((11.0 - D) / 3.0, 0, 1)[..., None]
    col = col * (1 - close) + near * close
    col = col * (1 + rng.uniform(-0.12, 0.12, H.shape))[..., None]
    return np.clip(col, 0, 1).astype(np.float32)


def water_mesh(scenery: Scenery) -> Mesh:
    """A flat lake surface at the water level over the terrain's extent (lake track only)."""
    if scenery.water_level is None:
        return Mesh.empty()
    x0, x1 = scenery.grid_x.min(), scenery.grid_x.max()
    y0, y1 = scenery.grid_y.min(), scenery.grid_y.max()
    z = scenery.water_level
    pos = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], np.float32)
    verts = _vertices(pos, np.tile([0, 0, 1.0], (4, 1)), np.tile([0.13, 0.33, 0.48], (4, 1)), MATERIALS["water"])
    return Mesh(verts, np.array([[0, 1, 2], [0, 2, 3]], np.uint32))
