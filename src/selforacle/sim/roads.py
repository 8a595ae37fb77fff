"""Shapes of closed roads: a spec's centre line, and the procedural road family `road:SEED` (NumPy only).

A road of the family is a star-shaped loop r(theta) = R0 (1 + sum a_k cos(k theta + phi_k)) with r > 0
everywhere, so it never crosses itself. Its radius, harmonics, elevation waves, scenery seed and theme are drawn
from a generator seeded by SEED. A draw is kept only if it is valid: its tightest curve has a radius of at least
`ROAD_MIN_RADIUS`, its grade stays under `ROAD_MAX_GRADE`, and no two parts of the road that lie far apart along
it come closer than `ROAD_MIN_GAP` (room for the road, its curbs and the scenery between them). An invalid draw
is replaced by the next draw of the same generator, and after `_FREE_DRAWS` draws the harmonics shrink until the
shape is valid (a circle of radius R0 always is), so every seed gives one road, the same every time. The theme
(look, terrain, props) is `THEMES[SEED % 3]`: road:0 looks like the lake track, road:1 like jungle, road:2 like
mountain.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

#: Distance between centre-line samples [m].
SPACING = 0.5
#: Prefix of a procedural road's name.
ROAD_PREFIX = "road:"
#: The largest seed of a procedural road (seeds are 0 to 2^31 - 1).
SEED_MAX = 2**31 - 1
#: Looks of a road (palette, terrain, props): the named tracks'. A road's is THEMES[seed % 3].
THEMES: tuple[str, ...] = ("lake", "jungle", "mountain")
#: Smallest radius of curvature of a procedural road [m]: held at the 30 mph speed limit with 7 m/s^2 lateral
#: acceleration (the tyres hold 9.8), and looser than jungle's (20 m) and mountain's (12.5 m) tightest curves,
#: which the driving models are trained on.
ROAD_MIN_RADIUS = 25.0
#: Steepest grade of a procedural road (dz/ds; jungle's and mountain's reach 0.10).
ROAD_MAX_GRADE = 0.08
#: Least distance between two parts of a procedural road that are more than `_GAP_ARC` apart along it [m].
ROAD_MIN_GAP = 50.0
_GAP_ARC = 200.0
_FREE_DRAWS = 64
#: The valid forms of a track name, for error messages.
TRACK_FORMS = ("lake, jungle, mountain, road:SEED with SEED an integer 0 to 2147483647, or in a list "
               "road:FIRST-LAST (FIRST <= LAST)")
_ROAD_RE = re.compile(r"road:(\d+)")
_RANGE_RE = re.compile(r"road:(\d+)-(\d+)")


@dataclass(frozen=True)
class TrackSpec:
    """Shape parameters of one track: radius [m], harmonics (k, amplitude, phase), elevation waves (k, m, phase),
    the seed of its scenery, its theme (one of THEMES) and the seed of its road surface's look."""

    name: str
    radius: float
    harmonics: tuple[tuple[int, float, float], ...]
    elevation: tuple[tuple[int, float, float], ...] = ()
    scenery_seed: int = 0
    theme: str = ""
    look_seed: int = -1

    def __post_init__(self) -> None:
        if not self.theme:
            object.__setattr__(self, "theme", self.name)
        if self.look_seed < 0:
            object.__setattr__(self, "look_seed", 1000 + len(self.name))


def build_centre_line(spec: TrackSpec) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) centre-line points every SPACING m of arc and (N,) elevation [m] (0 at the start) of `spec`."""
    theta = np.linspace(0.0, 2 * np.pi, 40000, endpoint=False)
    r = np.ones_like(theta)
    for k, a, phase in spec.harmonics:
        r += a * np.cos(k * theta + phase)
    r *= spec.radius
    dense = np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1)
    closed = np.vstack([dense, dense[:1]])
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    length = cum[-1]
    n = int(round(length / SPACING))
    targets = np.arange(n) * (length / n)
    xy = np.stack([np.interp(targets, cum, closed[:, 0]), np.interp(targets, cum, closed[:, 1])], axis=1)
    z = np.zeros(n)
    for k, amp, phase in spec.elevation:
        z += amp * np.sin(2 * np.pi * k * targets / length + phase)
    z -= z[0]
    return xy, z


def unit_tangents(xy: np.ndarray) -> np.ndarray:
    """(N, 2) unit tangents of a closed polyline (central differences)."""
    d = (np.roll(xy, -1, axis=0) - np.roll(xy, 1, axis=0)) / 2.0
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def signed_curvature(tangent: np.ndarray, spacing: float = SPACING) -> np.ndarray:
    """(N,) signed curvature [1/m, + = turning left] from the unit tangents of a closed polyline."""
    t_prev, t_next = np.roll(tangent, 1, axis=0), np.roll(tangent, -1, axis=0)
    cross = t_prev[:, 0] * t_next[:, 1] - t_prev[:, 1] * t_next[:, 0]
    dot = (t_prev * t_next).sum(axis=1)
    return np.arctan2(cross, dot) / (2 * spacing)


def road_problems(xy: np.ndarray, z: np.ndarray) -> list[str]:
    """What makes a closed centre line invalid as a road of the family (empty when it is valid)."""
    problems = []
    radius = 1.0 / max(float(np.abs(signed_curvature(unit_tangents(xy))).max()), 1e-9)
    if radius < ROAD_MIN_RADIUS - 1e-6:
        problems.append(f"tightest radius {radius:.1f} m < {ROAD_MIN_RADIUS:g} m")
    grade = float(np.abs(np.roll(z, -1) - np.roll(z, 1)).max() / (2 * SPACING))
    if grade > ROAD_MAX_GRADE:
        problems.append(f"grade {grade:.3f} > {ROAD_MAX_GRADE:g}")
    step = 8  # every 4 m
    pts = xy[::step]
    n, pairs = len(pts), cKDTree(pts).query_pairs(ROAD_MIN_GAP, output_type="ndarray")
    if len(pairs):
        apart = np.abs(pairs[:, 0] - pairs[:, 1])
        arc = np.minimum(apart, n - apart) * step * SPACING
        if (arc > _GAP_ARC).any():
            problems.append(f"two parts of the road closer than {ROAD_MIN_GAP:g} m")
    return problems


def _draw(rng: np.random.Generator, theme: str) -> tuple[float, tuple, tuple]:
    radius = float(rng.uniform(150.0, 260.0))
    ks = rng.choice(np.arange(2, 8), size=int(rng.integers(2, 5)), replace=False)
    amps = rng.uniform(0.02, 0.25, size=len(ks))
    amps *= min(1.0, 0.55 / amps.sum())  # r >= 0.45 R0 > 0: a star-shaped loop, never self-crossing
    harmonics = tuple((int(k), round(float(a), 4), round(float(rng.uniform(0, 2 * np.pi)), 3))
                      for k, a in zip(ks, amps, strict=True))
    top = {"lake": 2.0, "jungle": 6.0, "mountain": 12.0}[theme]
    waves = tuple((int(rng.integers(1, 6)), round(float(rng.uniform(0.0, top)), 2),
                   round(float(rng.uniform(0, 2 * np.pi)), 3)) for _ in range(int(rng.integers(0, 3))))
    return radius, harmonics, waves


def road_spec(seed: int) -> TrackSpec:
    """The spec of road `seed` (0 to SEED_MAX): the first valid draw of its generator (see the module's text)."""
    seed = int(seed)
    if not 0 <= seed <= SEED_MAX:
        raise ValueError(f"road seed {seed} outside 0 to {SEED_MAX}")
    name, theme = f"{ROAD_PREFIX}{seed}", THEMES[seed % len(THEMES)]
    rng = np.random.default_rng([seed, 0x5E1F])
    scenery_seed, look_seed = (int(v) for v in rng.integers(0, 2**31, size=2))
    radius, harmonics, waves = _draw(rng, theme)
    for attempt in range(_FREE_DRAWS + 60):
        if attempt and attempt < _FREE_DRAWS:
            radius, harmonics, waves = _draw(rng, theme)
        elif attempt >= _FREE_DRAWS:  # shrink the last draw toward a circle
            harmonics = tuple((k, round(a * 0.85, 4), p) for k, a, p in harmonics)
            waves = tuple((k, round(m * 0.85, 2), p) for k, m, p in waves)
        spec = TrackSpec(name, radius, harmonics, waves, scenery_seed, theme, look_seed)
        if not road_problems(*build_centre_line(spec)):
            return spec
    return TrackSpec(name, radius, (), (), scenery_seed, theme, look_seed)


def road_seed(name: str) -> int | None:
    """The seed of a procedural road's name ('road:17' -> 17), None for any other name."""
    match = _ROAD_RE.fullmatch(name)
    return int(match.group(1)) if match else None


def expand_track_list(items: Sequence[str]) -> list[str]:
    """Names with ranges spelled out: ['lake', 'road:1-3'] -> ['lake', 'road:1', 'road:2', 'road:3'].

    A range whose first seed is above its last is left as it is, for the name check to refuse."""
    out: list[str] = []
    for item in items:
        match = _RANGE_RE.fullmatch(item)
        if match and int(match.group(1)) <= int(match.group(2)):
            out.extend(f"{ROAD_PREFIX}{s}" for s in range(int(match.group(1)), int(match.group(2)) + 1))
        else:
            out.append(item)
    return out
