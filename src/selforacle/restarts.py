"""The restart rule: when ACODS restarts the car after a misbehaviour, every monitor begins a new stream.

Online, the controller resets the oracle when the simulator reports a restart (`telemetry['restarted']`): the
monitor's history (an LSTM's frames, a forecaster's run-start statistics, a trend's baseline), the filter and
the alarm episode begin again; a route's odometer carries on, as the car is still on its route. Offline,
`restart_segments` cuts a recording at the same frames and every scorer treats each segment as a stream of its
own: the `groups` of `Monitor.score` and the filter of the evaluation (`filtered`). The restart frame, the last
flagged frame of a misbehaviour episode that more frames follow, is the first frame of the new stream.

A low-level module (NumPy only): the monitors, the evaluation and the study all apply the rule through it.
"""

from __future__ import annotations

import numpy as np

from selforacle.filters import causal_mean


def restart_segments(misbehaviour: np.ndarray | None, n: int | None = None) -> np.ndarray:
    """The stream (0, 1, ...) of each frame of a run whose per-frame misbehaviour flags are given: a new one
    begins at each restart frame. None (a recording without the column) gives one stream of `n` frames."""
    if misbehaviour is None:
        return np.zeros(int(n or 0), dtype=np.int64)
    flag = np.nan_to_num(np.asarray(misbehaviour, dtype=np.float64)) > 0
    restart = np.zeros(len(flag), dtype=np.int64)
    restart[:-1] = flag[:-1] & ~flag[1:]  # the last flagged frame of an episode, more frames after it
    return np.cumsum(restart)  # the restart frame already belongs to the new stream


def filtered(loss: np.ndarray, k: int, misbehaviour: np.ndarray | None = None) -> np.ndarray:
    """The causal mean of the last k losses of one run, begun again at each restart (what the online oracle's
    filter gives frame by frame)."""
    loss = np.asarray(loss, dtype=np.float64)
    return causal_mean(loss, k, restart_segments(misbehaviour, len(loss)))

