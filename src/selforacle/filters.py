"""The time-aware filters: the causal mean of the last k errors, batch (`causal_mean`) and streaming (`CausalMean`),
and the trend of that mean (`trend` / `Trend`): how much it rose over the last few seconds.

The paper smooths the reconstruction error with an AR model, alpha_0 = 0 and alpha_i = 1/k, which predicts x_t
from x_{t-1} .. x_{t-k}. Here the filtered score is the causal mean of the last k errors *including* the current
one: the same smoothing, but it reacts one frame sooner. At the start of a stream (fewer than k errors so far) it
is the mean of the errors seen so far. Unscored frames (NaN: an LSTM's first frames, a strided DeepRoad) are left
out of the mean; where a window holds no scored frame the score is undefined (NaN).

A low-level module: the monitors, the evaluation and the oracle all use it, and it imports nothing of theirs.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np


def stream_bounds(streams: np.ndarray) -> list[tuple[int, int]]:
    """(first, end) positions of each stream of a run, in order, from its frames' stream numbers
    (`selforacle.restarts.restart_segments`)."""
    streams = np.asarray(streams)
    if not len(streams):
        return []
    starts = np.flatnonzero(np.r_[True, streams[1:] != streams[:-1]])
    return list(zip(starts.tolist(), [*starts[1:].tolist(), len(streams)], strict=True))


def causal_mean(errors: np.ndarray, k: int, segments: np.ndarray | None = None) -> np.ndarray:
    """s[t] = mean of the finite values among errors[max(0, t-k+1)] .. errors[t]; NaN where there are none.

    Each window is summed on its own (no running sums), so a tiny error after a large one is not lost to
    cancellation; NaN marks a frame that was not scored. With `segments` (a non-decreasing stream number per
    frame, `selforacle.restarts.restart_segments`) no window reaches back into an earlier stream.
    """
    if k < 1:
        raise ValueError(f"filter k must be >= 1, got {k}")
    e = np.asarray(errors, dtype=np.float64)
    if e.size == 0:
        return e.copy()
    padded = np.concatenate([np.full(k - 1, np.nan), np.where(np.isfinite(e), e, np.nan)])
    windows = np.lib.stride_tricks.sliding_window_view(padded, k)
    if segments is not None:  # the values of an earlier stream leave the window, as if each stream were apart
        streams = np.asarray(segments)
        earlier = np.lib.stride_tricks.sliding_window_view(np.concatenate([np.full(k - 1, -1), streams]), k)
        windows = np.where(earlier == streams[:, None], windows, np.nan)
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


#: Defaults of the trend filter: 10 filtered values now against 10 values 60 frames (5 s) earlier.
TREND_WINDOW = 10
TREND_HORIZON = 60


def _check_trend(k: int, horizon: int, window: int) -> None:
    if k < 1 or horizon < 1 or window < 1:
        raise ValueError(f"trend needs k, horizon and window >= 1, got k={k}, horizon={horizon}, window={window}")


def trend(errors: np.ndarray, k: int, horizon: int = TREND_HORIZON, window: int = TREND_WINDOW) -> np.ndarray:
    """The error's rise: mean of the last `window` causal means minus the mean of `window` values `horizon` earlier.

    f = causal_mean(errors, k); d[t] = mean(f[t-window+1 .. t]) - mean(f[t-horizon-window+1 .. t-horizon]),
    each over its finite values; NaN until the earlier window holds one (the first `horizon` frames) or where
    either window holds none. Causal: d[t] uses errors up to t only. Can be negative (a falling error).
    """
    _check_trend(k, horizon, window)
    f = causal_mean(errors, k)
    now = causal_mean(f, window) if f.size else f
    earlier = np.full(f.shape, np.nan)
    earlier[horizon:] = now[:-horizon] if horizon < f.size else np.nan
    return now - earlier


class Trend:
    """Streaming twin of `trend`: push one error at a time, get the current rise (NaN while undefined)."""

    def __init__(self, k: int, horizon: int = TREND_HORIZON, window: int = TREND_WINDOW) -> None:
        _check_trend(k, horizon, window)
        self.k, self.horizon, self.window = k, horizon, window
        self._mean = CausalMean(k)
        self._now = CausalMean(window)
        self._past: deque[float] = deque(maxlen=horizon + 1)

    def push(self, error: float | None) -> float:
        """Add the newest error (None or NaN: not scored) and return the current trend (NaN if undefined)."""
        now = self._now.push(self._mean.push(error))
        self._past.append(now)
        if len(self._past) <= self.horizon:
            return math.nan
        return now - self._past[0]

    def reset(self) -> None:
        self._mean.reset()
        self._now.reset()
        self._past.clear()
