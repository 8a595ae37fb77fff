"""Time-aware filter and the online oracle that the simulator and the Udacity bridge call on every frame.

The paper smooths the reconstruction error with an AR model, alpha_0 = 0 and alpha_i = 1/k, which predicts x_t
from x_{t-1} .. x_{t-k}. Here the filtered score is the causal mean of the last k errors *including* the current
one: the same smoothing, but it reacts one frame sooner. At the start of a stream (fewer than k errors so far) it
is the mean of the errors seen so far. Unscored frames (NaN: an LSTM's first frames, a strided DeepRoad) are left
out of the mean; where a window holds no scored frame the score is undefined (NaN).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

if TYPE_CHECKING:
    from selforacle.monitors.base import Monitor

State = Literal["normal", "warning", "alarm"]
#: Self-healing actions on an alarm (the simulator and the Udacity bridge apply them until the score falls back).
HEALING: tuple[str, ...] = ("none", "slow", "stop")
#: Speed limit while the 'slow' action is active [mph].
SLOW_MPH = 10.0


def causal_mean(errors: np.ndarray, k: int) -> np.ndarray:
    """s[t] = mean of the finite values among errors[max(0, t-k+1)] .. errors[t]; NaN where there are none.

    Each window is summed on its own (no running sums), so a tiny error after a large one is not lost to
    cancellation; NaN marks a frame that was not scored.
    """
    if k < 1:
        raise ValueError(f"filter k must be >= 1, got {k}")
    e = np.asarray(errors, dtype=np.float64)
    if e.size == 0:
        return e.copy()
    padded = np.concatenate([np.full(k - 1, np.nan), np.where(np.isfinite(e), e, np.nan)])
    windows = np.lib.stride_tricks.sliding_window_view(padded, k)
    count = np.isfinite(windows).sum(axis=1)
    total = np.nansum(windows, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


class CausalMean:
    """Streaming twin of `causal_mean`: push one error at a time, get the filtered score."""

    def __init__(self, k: int) -> None:
        if k < 1:
            raise ValueError(f"filter k must be >= 1, got {k}")
        self.k = k
        self._window: deque[float] = deque(maxlen=k)

    def push(self, error: float | None) -> float:
        """Add the newest error (None or NaN: not scored) and return the current score (NaN if undefined)."""
        self._window.append(math.nan if error is None else float(error))
        finite = [v for v in self._window if math.isfinite(v)]
        return sum(finite) / len(finite) if finite else math.nan

    def reset(self) -> None:
        self._window.clear()


@dataclass(frozen=True)
class OracleStep:
    """What the oracle says about one frame: raw error, filtered score (None while undefined) and state."""

    loss: float | None
    score: float | None
    state: State
    threshold: float

    @property
    def alarm(self) -> bool:
        return self.state == "alarm"

    @property
    def confidence(self) -> int:
        """The modified Udacity simulator's confidence: 1 normal, 0 warning, -1 alarm."""
        return {"normal": 1, "warning": 0, "alarm": -1}[self.state]


class OnlineOracle:
    """Score a camera stream one frame at a time and raise alarms with self-healing.

    Parameters
    ----------
    monitor : a fitted monitor (see `selforacle.monitors.load_monitor`).
    epsilon : false-alarm rate of the alarm threshold theta.
    warning_epsilon : looser rate for the `warning` state (default 10 x epsilon, capped below 1).
    filter_k : moving-average length (default: the monitor's stored k).
    healing_frames : an alarm episode ends once the score stayed below theta this many frames (paper: 60).
    on_alarm : called once per alarm episode with the OracleStep that started it.
    """

    def __init__(
        self,
        monitor: Monitor,
        epsilon: float = 0.05,
        *,
        warning_epsilon: float | None = None,
        filter_k: int | None = None,
        healing_frames: int = 60,
        on_alarm: Callable[[OracleStep], None] | None = None,
    ) -> None:
        self.monitor = monitor
        self.epsilon = epsilon
        self.warning_epsilon = warning_epsilon if warning_epsilon is not None else min(10 * epsilon, 0.5)
        self.theta = monitor.threshold(epsilon)
        self.warning_theta = monitor.threshold(self.warning_epsilon)
        self.filter = CausalMean(filter_k or monitor.filter_k_)
        self.healing_frames = healing_frames
        self.on_alarm = on_alarm
        self._stream = monitor.stream()
        self.in_episode = False
        self._below = 0
        self.episodes = 0

    def reset(self) -> None:
        """Start a new stream (e.g. after the simulator restarts the car)."""
        self.filter.reset()
        self._stream = self.monitor.stream()
        self.in_episode = False
        self._below = 0

    def step(self, frame: np.ndarray) -> OracleStep:
        """Score one RGB uint8 frame (H, W, 3) as it comes from the camera."""
        loss = self._stream.push(frame)
        score = self.filter.push(loss)
        defined = math.isfinite(score)
        if defined and score >= self.theta:
            state: State = "alarm"
        elif defined and score >= self.warning_theta:
            state = "warning"
        else:
            state = "normal"
        result = OracleStep(loss=loss, score=score if defined else None, state=state, threshold=self.theta)
        if state == "alarm":
            self._below = 0
            if not self.in_episode:
                self.in_episode = True
                self.episodes += 1
                if self.on_alarm is not None:
                    self.on_alarm(result)
        elif self.in_episode:
            self._below += 1
            if self._below >= self.healing_frames:
                self.in_episode = False
                self._below = 0
        return result
