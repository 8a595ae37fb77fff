"""The forecaster's route map: where the car is on the road it drives, and the road's curvature ahead of it.

`Odometer` places the car on the route by integrating its own speed from the route's start (a restart puts the car
back at the nearest centre point, so the integral stays on the road); `Route` reads the simulator track's mean
|curvature| at the points `features.ROUTE_AHEAD_M` ahead. It reads the simulator's tracks (`selforacle.sim.tracks`;
importing the simulator loads nothing above it, so the monitors may).
"""

from __future__ import annotations

import numpy as np

from selforacle.errors import DataError
from selforacle.monitors.forecaster.features import ROUTE_AHEAD_M, ROUTE_SMOOTH_M
from selforacle.sim.tracks import check_direction, check_track, get_track
from selforacle.sim.vehicle import MPH


class Route:
    """The map of one route (a simulator track in a direction): the road's mean |curvature| [1/m] over
    `ROUTE_SMOOTH_M` m around each point `ROUTE_AHEAD_M` ahead of an arc position."""

    def __init__(self, track: str, direction: str = "normal") -> None:
        try:
            road = get_track(check_track(track), check_direction(direction))
        except (LookupError, ValueError) as exc:
            raise DataError(f"route {track}:{direction}: {exc}") from None
        self.track, self.direction, self.length = road.name, road.direction, float(road.length)
        n = len(road)
        width = max(1, int(round(ROUTE_SMOOTH_M / (self.length / n))))
        kappa = np.abs(road.curvature)
        self._smooth = np.convolve(np.tile(kappa, 3), np.ones(width) / width, mode="same")[n:2 * n]

    @classmethod
    def parse(cls, spec: str) -> Route:
        """'track' or 'track:direction' (e.g. 'lake', 'mountain:reverse', 'road:7:reverse')."""
        track, _, direction = str(spec).strip().rpartition(":")
        if direction not in ("normal", "reverse"):
            track, direction = str(spec).strip(), "normal"
        return cls(track.strip(), direction)

    def curvature_ahead(self, s: np.ndarray) -> np.ndarray:
        """(n, len(ROUTE_AHEAD_M)) route rows at arc positions `s` [m]."""
        n = len(self._smooth)
        s = np.asarray(s, dtype=np.float64)[:, None] + np.asarray(ROUTE_AHEAD_M, dtype=np.float64)[None]
        return self._smooth[np.round((s % self.length) / self.length * n).astype(np.int64) % n]


class Odometer:
    """Arc position [m] along the route from the car's own speed [mph]: s_t = sum of v_i / fps for i <= t."""

    def __init__(self, fps: float) -> None:
        if not fps > 0:
            raise DataError(f"the odometer needs a positive frame rate, got {fps!r}")
        self.step_m = MPH / float(fps)
        self.s = 0.0

    def push(self, speed: float) -> float:
        self.s += float(speed) * self.step_m
        return self.s

    def run(self, speed: np.ndarray) -> np.ndarray:
        """The positions of a whole run, as `push` gives them frame by frame."""
        out = np.empty(len(speed))
        for t, v in enumerate(np.asarray(speed, dtype=np.float64)):
            out[t] = self.push(v)
        return out


def route_rows(route: Route, speed: np.ndarray, fps: float) -> np.ndarray:
    """(n, len(ROUTE_NAMES)) route base rows of one run from its speed column."""
    return route.curvature_ahead(Odometer(fps).run(speed))
