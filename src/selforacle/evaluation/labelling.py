"""Label and score recorded runs: each run's anomalous and normal windows (`selforacle.labels`) scored with a
monitor's errors filtered by the causal mean of k frames, as a window table (docs/evaluation.md, rules 1-6).

The labels themselves (`label_run`, `score_windows`, ...) live in `selforacle.labels`, which imports numpy and
pandas only; `label_run` and `score_windows` are importable from here too.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from selforacle.evaluation.scores_io import split_runs
from selforacle.labels import RunLabels, check_params, label_run, score_windows, windows_table
from selforacle.restarts import filtered

__all__ = ["label_run", "label_scores", "label_windows", "score_windows"]


def label_windows(
    misbehaviour: np.ndarray,
    errors: np.ndarray,
    *,
    frames: np.ndarray | None = None,
    run: str = "0",
    window: int = 30,
    reaction: int = 50,
    healing: int = 60,
    filter_k: int = 1,
) -> pd.DataFrame:
    """Label and score one run: the window table with score = max of s = causal_mean(errors, k) per window, begun again at each restart.

    `errors` holds NaN for unscored frames; `frames` (default 0..n-1) are the frame numbers in the table.
    """
    check_params(window, reaction, healing, filter_k)
    return windows_table([_run_windows(misbehaviour, errors, frames, run, window, reaction, healing, filter_k)])


def _run_windows(misbehaviour: np.ndarray, errors: np.ndarray, frames: np.ndarray | None, run: str, window: int,
                 reaction: int, healing: int, filter_k: int) -> tuple[str, RunLabels, np.ndarray, np.ndarray | None]:
    """One run's labels and window scores, as `windows_table` takes them."""
    m = np.asarray(misbehaviour)
    e = np.asarray(errors, dtype=np.float64)
    if len(m) != len(e):
        raise ValueError(f"{len(m)} misbehaviour flags but {len(e)} errors")
    labels = label_run(m, window=window, reaction=reaction, healing=healing)
    return run, labels, score_windows(filtered(e, filter_k, m), labels), frames


def label_scores(
    df: pd.DataFrame, *, window: int = 30, reaction: int = 50, healing: int = 60, filter_k: int = 1
) -> pd.DataFrame:
    """Window table of every run of a checked scores table (see `selforacle.evaluation.scores_io.check_scores`)."""
    check_params(window, reaction, healing, filter_k)
    return windows_table(
        _run_windows(rows["misbehaviour"].to_numpy(), rows["loss"].to_numpy(), rows["frame"].to_numpy(), run,
                     window, reaction, healing, filter_k)
        for run, rows in split_runs(df)
    )
