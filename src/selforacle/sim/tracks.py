"""The closed-loop tracks: centre lines, elevation and projection of a position onto the road.

Each track is a star-shaped loop r(theta) = R0 (1 + sum a_k cos(k theta + phi_k)) resampled every `SPACING`
metres of arc length, with an elevation profile z(s). The three named tracks are fixed; `road:SEED` names a road
of the procedural family (`selforacle.sim.roads`). The geometry depends only on the track's name, so a
model trained on one run's frames sees the same road in every later run. `Track.directed("reverse")` gives the
same road driven the other way (arrays reversed), so everything downstream treats both directions alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.spatial import cKDTree

from selforacle.errors import TrackNameError, UnknownIdError
from selforacle.sim.roads import (
    ROAD_PREFIX,
    SEED_MAX,
    SPACING,
    TRACK_FORMS,
    TrackSpec,
    build_centre_line,
    expand_track_list,
    road_seed,
    road_spec,
    signed_curvature,
    unit_tangents,
)

#: Names of the fixed tracks, in the paper's order (procedural roads are named `road:SEED`).
TRACKS: tuple[str, ...] = ("lake", "jungle", "mountain")
#: Driving directions.
DIRECTIONS: tuple[str, ...] = ("normal", "reverse")
#: The most roads one range may name.
MAX_RANGE = 10_000
#: Half of the asphalt width [m] (the road is 8 m wide, two 4 m lanes).
HALF_WIDTH = 4.0
#: Width of the red/white curb outside each edge line [m].
CURB_WIDTH = 0.6


SPECS: dict[str, TrackSpec] = {
    "lake": TrackSpec("lake", 190.0, ((2, 0.18, 0.3), (3, 0.07, 1.0), (5, 0.02, 0.5)), (), 11),
    "jungle": TrackSpec(
        "jungle", 213.0, ((6, 0.071, 5.06), (2, 0.241, 0.95), (7, 0.049, 5.62), (3, 0.075, 3.7)),
        ((3, 5.0, 0.4), (5, 2.0, 1.3)), 22,
    ),
    "mountain": TrackSpec(
        "mountain", 255.0, ((3, 0.161, 0.92), (2, 0.243, 1.67), (5, 0.112, 5.68), (6, 0.003, 0.06)),
        ((2, 10.0, 0.0), (5, 2.5, 2.0)), 33,
    ),
}


def check_track(name: str) -> str:
    """The canonical name of track `name` (a named track, or 'road:SEED' with SEED 0 to 2^31 - 1, leading zeros
    dropped); TrackNameError naming the valid forms otherwise."""
    name = str(name).strip()
    if name in TRACKS:
        return name
    seed = road_seed(name)
    if seed is None or seed > SEED_MAX:
        first, dash, last = name.removeprefix(ROAD_PREFIX).partition("-")
        reason = ("seed above 2147483647" if seed is not None else
                  "a range needs FIRST <= LAST" if dash and first.isdigit() and last.isdigit() else "")
        raise TrackNameError(name, TRACKS, TRACK_FORMS, reason)
    return f"{ROAD_PREFIX}{seed}"


def parse_tracks(items: str | list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """Track names from 'a,b' or a sequence, ranges ('road:1-12') spelled out, each checked and canonical, in
    order and without repeats."""
    parts = [p.strip() for p in items.split(",")] if isinstance(items, str) else [str(p).strip() for p in items]
    parts = [p for p in parts if p]
    for part in parts:
        first, _, last = part.removeprefix(ROAD_PREFIX).partition("-")
        if part.startswith(ROAD_PREFIX) and last.isdigit() and first.isdigit() \
                and int(last) - int(first) >= MAX_RANGE:
            raise TrackNameError(part, TRACKS, TRACK_FORMS, f"a range names at most {MAX_RANGE} roads")
    return tuple(dict.fromkeys(check_track(p) for p in expand_track_list(parts)))


def track_spec(name: str) -> TrackSpec:
    """The shape parameters of track `name` (checked)."""
    name = check_track(name)
    return SPECS[name] if name in SPECS else road_spec(road_seed(name) or 0)


def check_direction(direction: str) -> str:
    """Return `direction` if it is 'normal' or 'reverse', else raise UnknownIdError."""
    if direction not in DIRECTIONS:
        raise UnknownIdError("direction", direction, DIRECTIONS)
    return direction


@dataclass(frozen=True)
class Projection:
    """Where a point lies relative to the centre line: sample index, arc length [m], signed offset [m, + left]."""

    index: int
    s: float
    cte: float


@dataclass(eq=False)
class Track:
    """A closed centre line sampled every SPACING m, in the driving direction.

    Attributes
    ----------
    name, direction : track name and driving direction.
    xy : (N, 2) centre-line points [m]; z : (N,) elevation [m]; s : (N,) arc length from the start [m].
    tangent, normal : (N, 2) unit vectors (normal points left of the driving direction).
    curvature : (N,) signed curvature [1/m] (+ = turning left); grade : (N,) dz/ds.
    length : lap length [m]; half_width : half the asphalt width [m].
    """

    name: str
    direction: str
    xy: np.ndarray
    z: np.ndarray
    half_width: float = HALF_WIDTH
    s: np.ndarray = field(init=False)
    tangent: np.ndarray = field(init=False)
    normal: np.ndarray = field(init=False)
    curvature: np.ndarray = field(init=False)
    grade: np.ndarray = field(init=False)
    length: float = field(init=False)

    def __post_init__(self) -> None:
        nxt = np.roll(self.xy, -1, axis=0)
        seg = np.linalg.norm(nxt - self.xy, axis=1)
        self.length = float(seg.sum())
        self.s = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
        self.tangent = unit_tangents(self.xy)
        self.normal = np.stack([-self.tangent[:, 1], self.tangent[:, 0]], axis=1)
        self._yaw = np.arctan2(self.tangent[:, 1], self.tangent[:, 0])  # read every physics substep: once here
        self._yaw.flags.writeable = False
        self.curvature = signed_curvature(self.tangent)
        dz = np.roll(self.z, -1) - np.roll(self.z, 1)
        self.grade = dz / (2 * SPACING)
        self._tree = cKDTree(self.xy)

    def __len__(self) -> int:
        return len(self.xy)

    @property
    def yaw(self) -> np.ndarray:
        """Heading of the driving direction at each sample [rad, from +x, counter-clockwise]."""
        return self._yaw

    def directed(self, direction: str) -> Track:
        """The same road in `direction` ('normal' as built, 'reverse' driven the other way)."""
        check_direction(direction)
        if direction == self.direction:
            return self
        order = np.concatenate([[0], np.arange(len(self.xy) - 1, 0, -1)])
        return Track(self.name, direction, self.xy[order].copy(), self.z[order].copy(), self.half_width)

    def project(self, x: float, y: float, hint: int | None = None, window: int = 60) -> Projection:
        """Project a point onto the centre line, searching `window` samples around `hint` (or all, without)."""
        n = len(self.xy)
        if hint is None:
            _, i = self._tree.query((x, y))
            i = int(i)
        else:
            idx = np.arange(hint - window, hint + window + 1) % n
            pts = self.xy[idx]
            i = int(idx[np.argmin((pts[:, 0] - x) ** 2 + (pts[:, 1] - y) ** 2)])
        dx, dy = x - self.xy[i, 0], y - self.xy[i, 1]
        along = dx * self.tangent[i, 0] + dy * self.tangent[i, 1]
        cte = dx * self.normal[i, 0] + dy * self.normal[i, 1]
        return Projection(i, float((self.s[i] + along) % self.length), float(cte))

    def index_at(self, s: float) -> int:
        """Sample index nearest to arc length `s` (wrapped)."""
        return int(round((s % self.length) / self.length * len(self.xy))) % len(self.xy)

    def distance_to_road(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance [m] of each (M, 2) point to the nearest centre-line sample, and that sample's index."""
        dist, idx = self._tree.query(np.asarray(points, dtype=float))
        return dist, idx


@lru_cache(maxsize=16)
def _base_track(name: str) -> Track:
    xy, z = build_centre_line(track_spec(name))
    return Track(name, "normal", xy, z)


def get_track(name: str, direction: str = "normal") -> Track:
    """The (cached) track `name` in `direction`; raises TrackNameError or UnknownIdError for a bad name or
    direction."""
    name = check_track(name)
    check_direction(direction)
    return _base_track(name).directed(direction)


def lap_seconds(track: Track, speed: float = 30 * 0.44704) -> float:
    """Time of one lap at a constant `speed` [m/s] (30 mph by default)."""
    return track.length / speed if speed > 0 else math.inf
