"""A perfect monitor for the closed loop: alarms on a fixed schedule, the open-loop run's anomalous windows.

The upper bound of what a healing policy can prevent when the alarms come exactly where the evaluation wants
them (`benchmarks/bench_healing_bound.py`). The episodes follow the online oracle's rule (`selforacle.alarms`).
"""

from __future__ import annotations

import numpy as np

from selforacle.alarms import Episodes
from selforacle.evaluation.labelling import episodes
from selforacle.oracle import OracleStep


def foresight_alarms(misbehaviour: np.ndarray, window: int, reaction: int, *, through: bool = False) -> np.ndarray:
    """Per-frame alarm flags of a perfect monitor: True on [t - reaction - window, t - reaction - 1] (clipped at 0)
    for the start t of each episode of consecutive misbehaviour frames; `through`: on [t - reaction - window, t - 1],
    so that healing lasts until the misbehaviour would have started and `healing_frames` frames beyond."""
    m = np.asarray(misbehaviour, dtype=bool)
    alarm = np.zeros(len(m), dtype=bool)
    for t in episodes(m)[0]:
        alarm[max(0, t - reaction - window):t if through else max(0, t - reaction)] = True
    return alarm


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
