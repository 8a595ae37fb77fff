"""Split one recorded run into labelled anomalous and normal windows (paper section 5.5.1; docs/evaluation.md, rules 1-6).

Pure: it imports numpy and pandas only, so that the monitors (the forecaster learns from these labels) and the
evaluation read it without importing each other. Scoring a run's windows with a monitor's filtered errors and
labelling a scores table (`label_windows`, `label_scores`) are in `selforacle.evaluation.labelling`.

Positions t = 0 .. n-1 are the frames of one run in order of frame number; m[t] = 1 marks a misbehaviour frame.
The labels depend on m only (`label_run`), so they are computed once per run and reaction period and then scored
with any monitor's errors (`score_windows`).

Rules, with window a, reaction r, healing h:

* an episode is a maximal run of misbehaviour frames [t_i, u_i];
* healing frames are u_i+1 .. min(u_i+h, n-1) of each episode, less the misbehaviour frames;
* [max(0, t_i-r-a), t_i-1] is never part of a normal window; if t_i >= r+a and no frame of [t_i-r-a, t_i-1] is
  misbehaviour or healing, [t_i-r-a, t_i-r-1] is the episode's anomalous window;
* the remaining frames, less the last r+a of the run, form maximal segments [p, q], each cut into windows of a
  frames from q backwards; a remainder shorter than a at the segment's start is left out;
* a window's score is the max of the filtered score s over its frames where s is defined; a window where s is
  nowhere defined is left out.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import pandas as pd

#: Window kinds as they appear in window tables.
ANOMALOUS = "anomalous"
NORMAL = "normal"
#: Columns of a window table, in order (`counted_as`/`alarm` are added by `selforacle.evaluation.metrics`).
WINDOW_COLUMNS: tuple[str, ...] = ("run", "kind", "first_pos", "last_pos", "first_frame", "last_frame", "score")


@dataclass(frozen=True)
class RunLabels:
    """The windows of one run, sorted by first position; arrays of equal length (positions inclusive)."""

    anomalous: np.ndarray  # bool, True for an anomalous window
    first: np.ndarray  # int64 first position
    last: np.ndarray  # int64 last position
    n_frames: int

    def __len__(self) -> int:
        return len(self.first)


def check_params(window: int, reaction: int, healing: int, filter_k: int | None = None) -> None:
    """Raise ValueError unless a >= 1, r >= 0, h >= 0 (and k >= 1 when given) are integers."""
    for name, value, low in (("window", window, 1), ("reaction", reaction, 0), ("healing", healing, 0)) + (
        (("filter_k", filter_k, 1),) if filter_k is not None else ()
    ):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")


def episodes(misbehaviour: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end positions (inclusive) of the maximal runs of misbehaviour frames."""
    m = np.asarray(misbehaviour, dtype=bool)
    padded = np.concatenate([[False], m, [False]]).astype(np.int8)
    change = np.diff(padded)
    starts = np.flatnonzero(change == 1)
    ends = np.flatnonzero(change == -1) - 1
    return starts, ends


def _cover(n: int, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Boolean mask of the union of the inclusive ranges [lo_j, hi_j] (empty where hi < lo), clipped to 0..n-1."""
    lo = np.clip(lo, 0, n)
    hi = np.clip(hi, -1, n - 1)
    keep = hi >= lo
    delta = np.zeros(n + 1, dtype=np.int64)
    np.add.at(delta, lo[keep], 1)
    np.add.at(delta, hi[keep] + 1, -1)
    return np.cumsum(delta[:n]) > 0


def healing_mask(misbehaviour: np.ndarray, healing: int) -> np.ndarray:
    """True on the healing frames: u_i+1 .. min(u_i+h, n-1) after each episode, less misbehaviour frames."""
    m = np.asarray(misbehaviour, dtype=bool)
    _, ends = episodes(m)
    return _cover(len(m), ends + 1, ends + healing) & ~m


def label_run(misbehaviour: np.ndarray, *, window: int = 30, reaction: int = 50, healing: int = 60) -> RunLabels:
    """Anomalous and normal windows of one run from its misbehaviour flags (positions in frame order).

    Parameters
    ----------
    misbehaviour : shape (n,), 0/1 or bool, one entry per frame in order of frame number.
    window, reaction, healing : a, r, h in frames.
    """
    check_params(window, reaction, healing)
    m = np.asarray(misbehaviour, dtype=bool)
    n = len(m)
    a, r = int(window), int(reaction)
    starts, _ = episodes(m)
    heal = healing_mask(m, healing)
    blocked = m | heal
    blocked_before = np.concatenate([[0], np.cumsum(blocked)])  # blocked frames in [0, t) = blocked_before[t]

    # Anomalous windows: t_i >= r + a and no misbehaviour/healing frame in [t_i - r - a, t_i - 1].
    cand = starts[starts >= r + a]
    clean = blocked_before[cand] - blocked_before[cand - r - a] == 0
    anom_first = cand[clean] - r - a
    anom_last = anom_first + a - 1

    # Normal windows: segments of eligible frames cut from their end backwards.
    eligible = ~blocked & ~_cover(n, starts - r - a, starts - 1)
    eligible[max(0, n - r - a):] = False
    padded = np.concatenate([[False], eligible, [False]]).astype(np.int8)
    change = np.diff(padded)
    seg_p = np.flatnonzero(change == 1)
    seg_q = np.flatnonzero(change == -1) - 1
    count = (seg_q - seg_p + 1) // a
    seg_of = np.repeat(np.arange(len(seg_q)), count)
    # j-th window from the segment's end (j = count-1 .. 0 so windows come out in ascending order)
    offset = np.concatenate([np.arange(c - 1, -1, -1) for c in count]) if len(count) else np.zeros(0, np.int64)
    norm_last = seg_q[seg_of] - offset.astype(np.int64) * a
    norm_first = norm_last - a + 1

    first = np.concatenate([anom_first, norm_first]).astype(np.int64)
    last = np.concatenate([anom_last, norm_last]).astype(np.int64)
    kind = np.concatenate([np.ones(len(anom_first), bool), np.zeros(len(norm_first), bool)])
    order = np.argsort(first, kind="stable")
    return RunLabels(anomalous=kind[order], first=first[order], last=last[order], n_frames=n)


def score_windows(scores: np.ndarray, labels: RunLabels) -> np.ndarray:
    """Max of the defined (finite) filtered scores over each window; NaN where a window has none."""
    s = np.asarray(scores, dtype=np.float64)
    if len(s) != labels.n_frames:
        raise ValueError(f"{len(s)} scores for a run of {labels.n_frames} frames")
    if len(labels) == 0:
        return np.zeros(0, dtype=np.float64)
    s = np.where(np.isfinite(s), s, np.nan)
    padded = np.concatenate([s, [np.nan]])
    idx = np.empty(2 * len(labels), dtype=np.int64)
    idx[0::2] = labels.first
    idx[1::2] = labels.last + 1
    return np.fmax.reduceat(padded, idx)[0::2]


def windows_table(runs: Iterable[tuple[str, RunLabels, np.ndarray, np.ndarray | None]]) -> pd.DataFrame:
    """The window table (columns `WINDOW_COLUMNS`) of several runs, each given as (run, labels, window scores,
    frame numbers or None for 0..n-1), windows without a defined score left out: their tables one after the
    other, built as one frame (a study evaluates thousands of runs' tables, and a frame per run costs more than
    its windows)."""
    columns: dict[str, list[np.ndarray]] = {c: [] for c in WINDOW_COLUMNS}
    for run, labels, window_scores, frames in runs:
        frames = np.arange(labels.n_frames, dtype=np.int64) if frames is None else np.asarray(frames, np.int64)
        keep = ~np.isnan(window_scores)
        first, last = labels.first[keep], labels.last[keep]
        columns["run"].append(np.full(len(first), run, dtype=object))
        columns["kind"].append(np.where(labels.anomalous[keep], ANOMALOUS, NORMAL).astype(object))
        columns["first_pos"].append(first.astype(np.int64))
        columns["last_pos"].append(last.astype(np.int64))
        columns["first_frame"].append(frames[first])
        columns["last_frame"].append(frames[last])
        columns["score"].append(np.asarray(window_scores, dtype=np.float64)[keep])
    empty = {"run": object, "kind": object, "score": np.float64}
    return pd.DataFrame({c: np.concatenate(parts) if parts else np.zeros(0, dtype=empty.get(c, np.int64))
                         for c, parts in columns.items()}, columns=list(WINDOW_COLUMNS))

