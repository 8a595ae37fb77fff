"""Online scorers a monitor's `stream()` returns: one raw frame in, one score out (None while it cannot score)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from selforacle.filters import Trend

if TYPE_CHECKING:
    from selforacle.monitors.base import Monitor


class TrendStream:
    """Online trend: wraps a monitor's raw stream and turns each raw error into the current trend."""

    def __init__(self, inner: FrameStream, trend_filter: Trend) -> None:
        self.inner = inner
        self.trend = trend_filter

    def push(self, frame: np.ndarray) -> float | None:
        value = self.trend.push(self.inner.push(frame))
        return value if math.isfinite(value) else None


class FrameStream:
    """Online scoring of single frames: preprocess, then score one at a time."""

    def __init__(self, monitor: Monitor) -> None:
        self.monitor = monitor

    def push(self, frame: np.ndarray) -> float | None:
        """Score one raw RGB uint8 frame; None while the monitor cannot score yet (sequence models)."""
        prepared = self.monitor.preprocess(frame)[None]
        value = float(self.monitor._score(prepared, np.zeros(1, dtype=np.int64))[0])
        return value if math.isfinite(value) else None
