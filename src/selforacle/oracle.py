"""The online oracle that the simulator and the Udacity bridge call on every frame.

The filter it applies (`CausalMean`; batch: `causal_mean`) lives in `selforacle.filters`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from selforacle.filters import CausalMean

if TYPE_CHECKING:
    from selforacle.monitors.base import Monitor

State = Literal["normal", "warning", "alarm"]
#: Self-healing actions on an alarm (the simulator and the Udacity bridge apply them until the score falls back).
HEALING: tuple[str, ...] = ("none", "slow", "stop")
#: Speed limit while the 'slow' action is active [mph].
SLOW_MPH = 10.0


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
    runtime : 'torch' (default) or 'onnx': per-frame scoring on onnxruntime (single-image reconstructors only).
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
        runtime: str = "torch",
    ) -> None:
        if runtime != "torch":
            from selforacle.monitors.export import with_runtime

            monitor = with_runtime(monitor, runtime)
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
