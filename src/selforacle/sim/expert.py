"""The built-in expert driver of training mode: pure pursuit with human-like noise and edge recoveries.

It follows a target line offset from the centre line. The offset drifts like a person's (an Ornstein-Uhlenbeck
process, about +-0.6 m) and now and then (about once every 25 s) it swings out toward a road edge
(1.8-2.6 m) and back, so the recorded data shows how to come back to the centre. Speed follows the curvature
ahead so that lateral acceleration stays below `max_lateral` [m/s^2].
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np

from selforacle.sim.tracks import Track
from selforacle.sim.vehicle import MAX_STEER, MPH, WHEELBASE

Telemetry = dict[str, object]
#: What changes while the expert drives (`ExpertDriver.snapshot`).
_STATE: tuple[str, ...] = ("rng", "_offset", "_excursion", "_excursion_target", "_excursion_timer", "_hint", "_steer")


class ExpertDriver:
    """Pure-pursuit agent: call it with (frame, telemetry) and it returns (steering, throttle).

    Parameters
    ----------
    track : the directed track being driven (its centre line is the expert's map).
    speed_limit : target top speed [mph].
    noise : scale of the human-like lateral drift (0 = a perfect line).
    recoveries : whether to swing toward the road edges now and then.
    seed : seed of the noise.
    fps : call rate, for the noise dynamics [1/s].
    """

    def __init__(self, track: Track, *, speed_limit: float = 30.0, noise: float = 1.0, recoveries: bool = True,
                 seed: int = 0, fps: float = 12.0, max_lateral: float = 3.2) -> None:
        self.track = track
        self.speed_limit = speed_limit
        self.noise = noise
        self.recoveries = recoveries
        self.dt = 1.0 / fps
        self.max_lateral = max_lateral
        self.rng = np.random.default_rng(seed)
        self._offset = 0.0
        self._excursion = 0.0
        self._excursion_target = 0.0
        self._excursion_timer = 0.0
        self._hint: int | None = None
        self._steer = 0.0

    def __repr__(self) -> str:
        return f"ExpertDriver({self.track.name!r}, noise={self.noise}, recoveries={self.recoveries})"

    def reset(self) -> None:
        """Forget the lateral drift (after a restart)."""
        self._offset = self._excursion = self._excursion_target = self._excursion_timer = 0.0
        self._hint = None

    def snapshot(self) -> dict[str, Any]:
        """The driver's state (its drift, its random generator), for `restore` after a look-ahead."""
        return copy.deepcopy({name: getattr(self, name) for name in _STATE})

    def restore(self, state: dict[str, Any]) -> None:
        """Go back to a `snapshot`."""
        for name, value in copy.deepcopy(state).items():
            setattr(self, name, value)

    def _update_offset(self) -> float:
        theta, sigma = 0.4, 0.45 * self.noise
        self._offset += -theta * self._offset * self.dt + sigma * math.sqrt(self.dt) * self.rng.normal()
        self._offset = max(-1.0, min(1.0, self._offset))
        if self.recoveries and self.noise > 0:
            if self._excursion_timer <= 0 and self.rng.random() < self.dt / 25.0:
                self._excursion_target = self.rng.choice([-1.0, 1.0]) * self.rng.uniform(1.8, 2.6)
                self._excursion_timer = self.rng.uniform(2.0, 3.5)
            if self._excursion_timer > 0:
                self._excursion_timer -= self.dt
                if self._excursion_timer <= 0:
                    self._excursion_target = 0.0
            rate = 0.9 if self._excursion_target else 1.6
            self._excursion += (self._excursion_target - self._excursion) * min(1.0, rate * self.dt)
        return self._offset + self._excursion

    def __call__(self, frame: np.ndarray | None, telemetry: Telemetry) -> tuple[float, float]:
        t = self.track
        x, y, yaw = float(telemetry["x"]), float(telemetry["y"]), float(telemetry["yaw"])
        v = float(telemetry["speed"]) * MPH
        proj = t.project(x, y, self._hint)
        self._hint = proj.index
        offset = self._update_offset()
        n = len(t)
        per = t.length / n
        # keep the offset where the road bends sharply small (people cut less on hairpins)
        lookahead = 5.0 + 0.55 * v
        j = (proj.index + int(round(lookahead / per))) % n
        ahead = np.arange(proj.index, proj.index + int(round((12 + 2.2 * v) / per))) % n
        kappa = float(np.abs(t.curvature[ahead]).max())
        offset *= max(0.3, 1.0 - 25.0 * kappa)
        tx, ty = t.xy[j] + t.normal[j] * offset
        dx, dy = tx - x, ty - y
        lx = dx * math.cos(yaw) + dy * math.sin(yaw)
        ly = -dx * math.sin(yaw) + dy * math.cos(yaw)
        dist2 = max(lx * lx + ly * ly, 1e-6)
        delta = math.atan(2.0 * WHEELBASE * ly / dist2)
        steer = max(-1.0, min(1.0, -delta / MAX_STEER))  # positive = right (Udacity)
        self._steer += (steer - self._steer) * 0.7
        v_target = min(self.speed_limit * MPH, math.sqrt(self.max_lateral / max(kappa, 1e-4)))
        throttle = max(-1.0, min(1.0, 0.6 * (v_target - v)))
        return float(self._steer), float(throttle)
