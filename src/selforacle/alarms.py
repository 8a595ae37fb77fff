"""The alarm rule and the alarm episodes: the one place that compares a score with theta.

A frame raises an alarm when its filtered score is defined and >= theta (NaN or None: no alarm), in a scalar
form (`is_alarm`, what the online oracle calls per frame) and vectorised forms (`alarms`, `count_alarms`, what
offline scoring and the metrics call). An alarm episode starts at the first alarm, lasts through flicker (a
calm frame followed by a new alarm) and ends once `healing_frames` consecutive calm frames have passed: the
episode covers the alarm frames and those calm frames, the frame after them is free. A restart of the stream
(`Episodes.reset`) ends the episode. Self-healing (`selforacle.healing`) lasts exactly as long as an episode.
`OracleStep` is the oracle's verdict on one frame; it lives here so that the control step and the simulator's
recorder read it without importing the oracle (which reaches the monitors).

A low-level module like `selforacle.filters`: the monitors, the evaluation and the oracle all use it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

#: Calm frames after the last alarm that still belong to its episode (the paper's healing period h).
HEALING_FRAMES = 60


def is_alarm(score: float | None, theta: float) -> bool:
    """True when `score` is defined (not None, not NaN) and >= theta."""
    return score is not None and not math.isnan(score) and score >= theta


def alarms(scores: np.ndarray, theta: float) -> np.ndarray:
    """Vectorised `is_alarm`: a boolean array, False where the score is NaN."""
    s = np.asarray(scores, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return np.nan_to_num(s, nan=-np.inf) >= theta


def count_alarms(sorted_scores: np.ndarray, thetas: np.ndarray) -> np.ndarray:
    """How many of `sorted_scores` (ascending, no NaN) raise an alarm at each theta (the rule of `alarms`)."""
    s = np.asarray(sorted_scores, dtype=np.float64)
    return len(s) - np.searchsorted(s, np.asarray(thetas, dtype=np.float64), side="left")


def _check_healing_frames(healing_frames: int) -> int:
    if int(healing_frames) != healing_frames or healing_frames < 0:
        raise ValueError(f"healing_frames must be an integer >= 0, got {healing_frames}")
    return int(healing_frames)


class Episodes:
    """Streaming alarm episodes: push each frame's alarm flag, learn whether the frame is in an episode."""

    def __init__(self, healing_frames: int = HEALING_FRAMES) -> None:
        self.healing_frames = _check_healing_frames(healing_frames)
        self.active = False
        self.started = False  # the last pushed frame started an episode
        self.count = 0  # episodes started since construction (reset keeps it)
        self._calm = 0

    @property
    def ends_on_calm(self) -> bool:
        """True when pushing a calm frame now ends the running episode (that frame is the first outside it)."""
        return self.active and self._calm + 1 > self.healing_frames

    def push(self, alarm: bool) -> bool:
        """Add one frame; True when it belongs to an episode (an alarm, or one of the calm frames after one)."""
        self.started = False
        if alarm:
            self._calm = 0
            if not self.active:
                self.active = self.started = True
                self.count += 1
            return True
        if not self.active:
            return False
        self._calm += 1
        if self._calm > self.healing_frames:
            self.active, self._calm = False, 0
            return False
        return True

    def reset(self) -> None:
        """The stream restarts: the running episode (if any) ends here."""
        self.active = self.started = False
        self._calm = 0


def _latest_alarm(a: np.ndarray) -> np.ndarray:
    """Index of the latest alarm up to each frame (-1 before the first)."""
    idx = np.where(a, np.arange(len(a)), -1)
    return np.maximum.accumulate(idx) if len(a) else idx


def episode_mask(alarm: np.ndarray, healing_frames: int = HEALING_FRAMES) -> np.ndarray:
    """Vectorised `Episodes`: True on every frame of an episode, given one run's per-frame alarm flags."""
    a = np.asarray(alarm, dtype=bool)
    h = _check_healing_frames(healing_frames)
    last = _latest_alarm(a)
    return (last >= 0) & (np.arange(len(a)) - last <= h)


def episode_spans(alarm: np.ndarray, healing_frames: int = HEALING_FRAMES) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised `Episodes`: (first, last) frame of each episode (inclusive), given one run's alarm flags."""
    mask = np.concatenate([[False], episode_mask(alarm, healing_frames), [False]]).astype(np.int8)
    change = np.diff(mask)
    return np.flatnonzero(change == 1), np.flatnonzero(change == -1) - 1


def episode_count(alarm: np.ndarray, healing_frames: int = HEALING_FRAMES) -> int:
    """Number of episodes in one run's per-frame alarm flags."""
    return len(episode_spans(alarm, healing_frames)[0])


State = Literal["normal", "warning", "alarm"]


@dataclass(frozen=True)
class OracleStep:
    """What the oracle says about one frame: raw error, filtered score (None while undefined), state, and
    whether the frame belongs to an alarm episode (`healing`: the alarm frames and the calm frames after them)
    and whether it started one (`episode_start`)."""

    loss: float | None
    score: float | None
    state: State
    threshold: float
    healing: bool = False
    episode_start: bool = False

    @property
    def alarm(self) -> bool:
        return self.state == "alarm"

    @property
    def confidence(self) -> int:
        """The modified Udacity simulator's confidence of this frame's state: 1 normal, 0 warning, -1 alarm
        (the bridge sends -1 for every frame its healing policy acts on, see `Bridge`)."""
        return {"normal": 1, "warning": 0, "alarm": -1}[self.state]
