"""What stands around each road: props a car can hit, barriers and the terrain height field (NumPy only).

The layout is drawn from a generator seeded by the track's `scenery_seed`, so it is identical in every run and
both directions; what stands there and how the terrain rises follow the track's theme (a named track's own, or
the one a procedural road's seed chooses). ACODS uses the 2-D footprints (circles); the renderer draws the same props in 3-D.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from selforacle.sim.tracks import CURB_WIDTH, HALF_WIDTH, Track, check_track, get_track, track_spec

#: Prop kinds, in the order of their integer codes.
PROP_KINDS: tuple[str, ...] = ("tree", "pine", "bush", "rock", "pole", "sign", "barrier")
#: Kinds a car passes through (soft vegetation).
SOFT_KINDS = frozenset({"bush"})
#: Offset of mountain guard rails from the centre line [m] (beyond the curb).
BARRIER_OFFSET = HALF_WIDTH + CURB_WIDTH + 0.6
#: Terrain grid spacing [m] and margin around the track's bounding box [m].
TERRAIN_STEP = 8.0
TERRAIN_MARGIN = 130.0
#: Below this distance from the centre line the terrain is flat, just under the road [m].
FLAT_DISTANCE = 9.0
#: The lake theme's water level [m], and the least height of the road above the water: a road of the lake theme
#: that dips lower gets its lake lowered to `WATER_CLEARANCE` below its lowest point (the road is never flooded).
WATER_LEVEL = -1.2
WATER_CLEARANCE = 0.5


@dataclass(eq=False)
class Props:
    """Props as parallel arrays: kind code, position x, y, z [m], footprint radius [m], height [m], yaw, shade."""

    kind: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    radius: np.ndarray
    height: np.ndarray
    yaw: np.ndarray
    shade: np.ndarray

    def __len__(self) -> int:
        return len(self.kind)

    def of_kind(self, name: str) -> np.ndarray:
        """Indices of props of one kind."""
        return np.flatnonzero(self.kind == PROP_KINDS.index(name))

    def solid(self) -> np.ndarray:
        """Indices of props a car collides with."""
        soft = [PROP_KINDS.index(k) for k in SOFT_KINDS]
        return np.flatnonzero(~np.isin(self.kind, soft))


@dataclass(eq=False)
class Scenery:
    """Everything off the road: props, barrier rails (list of (M, 3) polylines), terrain grid, water level."""

    track: str
    props: Props
    barriers: list[np.ndarray]
    grid_x: np.ndarray
    grid_y: np.ndarray
    height: np.ndarray
    distance: np.ndarray
    side: np.ndarray
    water_level: float | None


def _noise(x: np.ndarray, y: np.ndarray, seed: int) -> np.ndarray:
    """Smooth deterministic noise in [-1, 1] from a few sinusoids."""
    rng = np.random.default_rng(seed)
    out = np.zeros_like(x, dtype=float)
    for _ in range(5):
        kx, ky = rng.normal(0, 1 / 60.0, 2)
        out += np.sin(2 * np.pi * (kx * x + ky * y) + rng.uniform(0, 2 * np.pi))
    return out / 2.5


def terrain_profile(theme: str, distance: np.ndarray, side: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """Terrain height relative to the nearest road point [m], by distance [m] and side (+1 inside the loop)."""
    d = np.maximum(distance - FLAT_DISTANCE, 0.0)
    inside = side > 0
    if theme == "lake":
        rise = np.where(inside, -np.minimum(0.12 * d, 3.0), np.minimum(0.04 * d, 5.0) * (1 + 0.6 * noise))
    elif theme == "jungle":
        rise = np.minimum(0.25 * d, 25.0) * (0.6 + 0.5 * noise) + 2.0 * noise * np.minimum(d / 20, 1)
    else:
        rise = np.where(inside, -np.minimum(0.8 * d, 45.0), np.minimum(1.3 * d, 70.0) * (1 + 0.25 * noise))
    return np.where(distance < FLAT_DISTANCE, -0.35, rise - 0.35)


def _build_terrain(track: Track, seed: int, theme: str) -> tuple[np.ndarray, ...]:
    lo = track.xy.min(axis=0) - TERRAIN_MARGIN
    hi = track.xy.max(axis=0) + TERRAIN_MARGIN
    gx = np.arange(lo[0], hi[0] + TERRAIN_STEP, TERRAIN_STEP)
    gy = np.arange(lo[1], hi[1] + TERRAIN_STEP, TERRAIN_STEP)
    X, Y = np.meshgrid(gx, gy)
    pts = np.stack([X.ravel(), Y.ravel()], axis=1)
    dist, idx = track.distance_to_road(pts)
    rel = pts - track.xy[idx]
    side = np.sign((rel * track.normal[idx]).sum(axis=1))
    noise = _noise(pts[:, 0], pts[:, 1], seed)
    h = track.z[idx] + terrain_profile(theme, dist, side, noise)
    shape = X.shape
    return X, Y, h.reshape(shape), dist.reshape(shape), side.reshape(shape)


class _Placer:
    """Rejection sampler that keeps props off the road and apart from each other."""

    def __init__(self, track: Track, rng: np.random.Generator) -> None:
        self.track, self.rng = track, rng
        self.rows: list[tuple[int, float, float, float, float, float, float, float]] = []

    def add(self, kind: str, x: float, y: float, radius: float, height: float, min_road: float) -> bool:
        dist, idx = self.track.distance_to_road(np.array([[x, y]]))
        if dist[0] < min_road or dist[0] - radius < HALF_WIDTH:  # no footprint on the asphalt, of any part of it
            return False
        for row in self.rows[-400:]:
            if (row[1] - x) ** 2 + (row[2] - y) ** 2 < (row[4] + radius + 0.3) ** 2:
                return False
        z = float(self.track.z[idx[0]]) - 0.2
        self.rows.append((PROP_KINDS.index(kind), x, y, z, radius, height,
                          float(self.rng.uniform(0, 2 * np.pi)), float(self.rng.uniform(0.8, 1.2))))
        return True

    def scatter(self, kind: str, count: int, dmin: float, dmax: float, side: float | None,
                radius: tuple[float, float], height: tuple[float, float]) -> None:
        """Place `count` props at offsets in [dmin, dmax] from the centre line, on `side` (+1 left, -1 right)."""
        t = self.track
        placed, tries = 0, 0
        while placed < count and tries < count * 20:
            tries += 1
            i = int(self.rng.integers(len(t)))
            sgn = side if side is not None else self.rng.choice([-1.0, 1.0])
            off = sgn * self.rng.uniform(dmin, dmax)
            x, y = t.xy[i] + t.normal[i] * off
            r = float(self.rng.uniform(*radius))
            placed += self.add(kind, float(x), float(y), r, float(self.rng.uniform(*height)), dmin - 0.05)

    def along(self, kind: str, every: float, offset: float, radius: float, height: float,
              where: np.ndarray | None = None) -> None:
        """Place props every `every` metres at a signed lateral `offset` (only at samples where `where`)."""
        t = self.track
        step = max(1, int(round(every / (t.length / len(t)))))
        for i in range(0, len(t), step):
            if where is not None and not where[i]:
                continue
            off = offset if offset != 0 else -np.sign(t.curvature[i]) * (HALF_WIDTH + CURB_WIDTH + 0.7)
            x, y = t.xy[i] + t.normal[i] * off
            self.add(kind, float(x), float(y), radius, height, abs(off) - 0.3)

    def props(self) -> Props:
        a = np.array(self.rows, dtype=float).reshape(-1, 8)
        return Props(a[:, 0].astype(np.int64), a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5], a[:, 6], a[:, 7])


def _barrier_rails(track: Track, offset: float) -> list[np.ndarray]:
    pts = track.xy + track.normal * offset
    rail = np.column_stack([pts, track.z + 0.0])
    return [np.vstack([rail, rail[:1]])]


def water_level(road_z: np.ndarray) -> float:
    """The lake theme's water level under a road of heights `road_z`: `WATER_LEVEL`, or lower where the road
    dips within `WATER_CLEARANCE` of it (the lake track's road lies at 0 m: its level stays -1.2 m)."""
    return float(min(WATER_LEVEL, float(np.min(road_z)) - WATER_CLEARANCE))


def get_scenery(name: str) -> Scenery:
    """The (cached) scenery of track `name`, built from its fixed seed and theme."""
    return _scenery(check_track(name))


@lru_cache(maxsize=4)
def _scenery(name: str) -> Scenery:
    spec = track_spec(name)
    theme = spec.theme
    track = get_track(name)
    rng = np.random.default_rng(spec.scenery_seed)
    placer = _Placer(track, rng)
    sharp = np.abs(track.curvature) > 1 / 45.0
    barriers: list[np.ndarray] = []
    near = HALF_WIDTH + CURB_WIDTH + 0.5
    if theme == "lake":
        placer.along("sign", 0.0, 0.0, 0.15, 2.2, where=sharp | (np.arange(len(track)) % 400 == 0))
        placer.along("pole", 60.0, -(near + 0.3), 0.15, 6.0)
        placer.scatter("tree", 90, 9.0, 50.0, -1.0, (0.5, 0.8), (6.0, 10.0))
        placer.scatter("tree", 12, 6.5, 14.0, 1.0, (0.4, 0.7), (5.0, 8.0))
        placer.scatter("rock", 40, near + 0.4, 16.0, 1.0, (0.4, 1.2), (0.5, 1.4))
        placer.scatter("bush", 60, 6.0, 20.0, -1.0, (0.5, 1.0), (0.6, 1.2))
    elif theme == "jungle":
        placer.along("sign", 0.0, 0.0, 0.15, 2.2, where=np.abs(track.curvature) > 1 / 30.0)
        placer.scatter("tree", 750, 6.5, 50.0, None, (0.4, 0.9), (7.0, 14.0))
        placer.scatter("bush", 320, near + 0.3, 12.0, None, (0.5, 1.2), (0.8, 1.8))
        placer.scatter("rock", 60, near + 0.4, 12.0, None, (0.4, 1.0), (0.5, 1.2))
        placer.along("pole", 80.0, near + 0.2, 0.12, 3.0)
    else:
        barriers = _barrier_rails(track, BARRIER_OFFSET)
        placer.along("sign", 12.0, -(near + 0.7), 0.15, 2.2, where=np.abs(track.curvature) > 1 / 30.0)
        placer.along("pole", 75.0, -(near + 0.3), 0.15, 5.0)
        placer.scatter("rock", 160, near + 0.5, 18.0, -1.0, (0.5, 1.6), (0.6, 2.2))
        placer.scatter("pine", 220, 10.0, 45.0, -1.0, (0.4, 0.7), (6.0, 11.0))
        placer.scatter("pine", 40, 12.0, 30.0, 1.0, (0.4, 0.7), (6.0, 11.0))
    props = placer.props()
    X, Y, H, D, S = _build_terrain(track, spec.scenery_seed, theme)
    water = water_level(track.z) if theme == "lake" else None
    return Scenery(name, props, barriers, X, Y, H, D, S, water)
