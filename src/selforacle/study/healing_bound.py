"""A perfect monitor for the closed loop: alarms on a fixed schedule, the open-loop run's anomalous windows.

The upper bound of what a healing policy can prevent when the alarms come exactly where the evaluation wants
them (`benchmarks/bench_healing_bound.py`). The episodes follow the online oracle's rule (`selforacle.alarms`).
"""

from __future__ import annotations

import numpy as np

from selforacle.alarms import Episodes
from selforacle.evaluation.safety_cost import foresight_alarms  # noqa: F401  (its old home)
from selforacle.oracle import OracleStep


class ForesightOracle:
    """An `Oracle` (step, reset) that ignores the frame and alarms on a fixed per-frame schedule."""

    def __init__(self, schedule: np.ndarray, healing_frames: int) -> None:
        self.schedule = np.asarray(schedule, dtype=bool)
        self.position = 0
        self._episodes = Episodes(healing_frames)

    def step(self, frame: np.ndarray) -> OracleStep:
        alarm = bool(self.position < len(self.schedule) and self.schedule[self.position])
        self.position += 1
        healing = self._episodes.push(alarm)
        return OracleStep(loss=float(alarm), score=float(alarm), state="alarm" if alarm else "normal",
                          threshold=1.0, healing=healing, episode_start=self._episodes.started)

    def reset(self) -> None:
        self._episodes.reset()  # a restart ends the episode; the schedule keeps counting frames
