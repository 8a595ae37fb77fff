"""The online oracle that the simulator and the Udacity bridge call on every frame.

The filter it applies (`CausalMean`; batch: `causal_mean`) lives in `selforacle.filters`, the alarm rule and the
alarm episodes (`is_alarm`, `Episodes`) and the per-frame verdict (`OracleStep`) in `selforacle.alarms`; the
oracle puts them together per frame and reports the episode state that the healing policy (`selforacle.healing`)
acts on.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING

import numpy as np

from selforacle.alarms import HEALING_FRAMES, Episodes, OracleStep, State, is_alarm
from selforacle.errors import DataError
from selforacle.filters import CausalMean
from selforacle.healing import HEALING, SLOW_MPH  # noqa: F401  (re-exported: their old home)

if TYPE_CHECKING:
    from selforacle.monitors.base import Monitor


class OnlineOracle:
    """Score a camera stream one frame at a time and raise alarms with self-healing.

    Parameters
    ----------
    monitor : a fitted monitor (see `selforacle.monitors.load_monitor`).
    epsilon : false-alarm rate of the alarm threshold theta.
    warning_epsilon : looser rate for the `warning` state (default 10 x epsilon, capped below 1).
    filter_k : moving-average length (default: the monitor's stored k).
    healing_frames : an alarm episode ends after this many calm frames (no alarm) in a row (paper: 60).
    on_alarm : called once per alarm episode with the OracleStep that started it.
    runtime : 'torch' (default) or 'onnx': per-frame scoring on onnxruntime (single-image reconstructors only).

    A restart (`reset`) ends the running episode; `episodes` counts the episodes over the oracle's life.
    """

    def __init__(
        self,
        monitor: Monitor,
        epsilon: float = 0.05,
        *,
        warning_epsilon: float | None = None,
        filter_k: int | None = None,
        healing_frames: int = HEALING_FRAMES,
        on_alarm: Callable[[OracleStep], None] | None = None,
        runtime: str = "torch",
    ) -> None:
        if runtime != "torch":
            from selforacle.monitors.export import with_runtime

            monitor = with_runtime(monitor, runtime)
        self.monitor = monitor
        try:  # True when the monitor reads the car's telemetry too (the forecaster): `step` is given it
            self.needs_telemetry = bool(monitor.reads_telemetry)
        except AttributeError:
            raise DataError(f"{type(monitor).__name__} does not declare reads_telemetry: an online monitor is a "
                            "selforacle.monitors.base.Monitor or declares what it reads") from None
        self.epsilon = epsilon
        self.warning_epsilon = warning_epsilon if warning_epsilon is not None else min(10 * epsilon, 0.5)
        self.theta = monitor.threshold(epsilon)
        self.warning_theta = monitor.threshold(self.warning_epsilon)
        self.filter = CausalMean(filter_k or monitor.filter_k_)
        self.healing_frames = healing_frames
        self.on_alarm = on_alarm
        self._stream = monitor.stream()
        self._episodes = Episodes(healing_frames)

    @property
    def in_episode(self) -> bool:
        """True while an alarm episode runs (after the last step)."""
        return self._episodes.active

    @property
    def episodes(self) -> int:
        """Alarm episodes started so far (restarts included)."""
        return self._episodes.count

    def reset(self) -> None:
        """Start a new stream (e.g. after the simulator restarts the car)."""
        self.filter.reset()
        self._stream = self.monitor.stream()
        self._episodes.reset()

    def step(self, frame: np.ndarray, telemetry: Mapping[str, float] | None = None) -> OracleStep:
        """Score one RGB uint8 frame (H, W, 3) as it comes from the camera; `telemetry` (speed now, the last
        command: steering, throttle, brake) for a monitor that reads it (`needs_telemetry`)."""
        loss = self._stream.push(frame, telemetry) if self.needs_telemetry else self._stream.push(frame)
        score = self.filter.push(loss)
        defined = math.isfinite(score)
        if is_alarm(score, self.theta):
            state: State = "alarm"
        elif is_alarm(score, self.warning_theta):
            state = "warning"
        else:
            state = "normal"
        healing = self._episodes.push(state == "alarm")
        result = OracleStep(loss=loss, score=score if defined else None, state=state, threshold=self.theta,
                            healing=healing, episode_start=self._episodes.started)
        if result.episode_start and self.on_alarm is not None:
            self.on_alarm(result)
        return result
