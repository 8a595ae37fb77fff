"""The three evaluation protocols: `strict`, `paper` and `nominal`.

* `strict` (this project's default): scikit-learn AUCs over every window of the runs, anomalous = 1, and the
  counts of `selforacle.evaluation.metrics` (a normal window is suppressed after an *adjacent* alarming one).
* `paper`: the 2020 scripts (`eval_window.py`, `b_precision_recall_auroc.py`). Thresholds are
  `sorted(scores)[::20]`; at each, a normal alarming window is suppressed (neither FP nor TN) when the window just
  before it in its run's sequence of windows is normal and alarms too; a rate with a 0 denominator is -1; the AUCs
  are trapezoids (`sklearn.metrics.auc`) over the points stably sorted by FPR (ROC) or by TPR (PR).
* `nominal`: positives are the anomalous windows of the unexpected-condition runs, negatives the normal windows
  of the nominal runs (no suppression); scikit-learn AUCs, and per theta TPR, FPR, precision, F1 and F3.

All of them work on window tables (`selforacle.labels.WINDOW_COLUMNS`) and on plain arrays (for the
bootstrap, which resamples runs many times).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from selforacle.evaluation.metrics import (
    assemble,
    auc_arrays,
    auc_scores,
    counts_at,
    counts_sorted,
    f_beta,
    metrics_at,
    predecessor_scores,
)
from selforacle.labels import ANOMALOUS, NORMAL

#: Protocol names, strict (the default) first.
PROTOCOLS: tuple[str, ...] = ("strict", "paper", "nominal")
#: The 2020 scripts' AUROC_CALC_SAMPLING_FACTOR: every 20th sorted score is a threshold.
PAPER_SAMPLING = 20
#: Prefix of the nominal runs' names in a nominal-protocol window table (keeps them apart from unexpected runs).
NOMINAL_PREFIX = "nominal/"


def _scored(windows: pd.DataFrame) -> pd.DataFrame:
    """The windows with a score (the 2020 scripts drop unscored windows before forming the sequence)."""
    score = windows["score"].to_numpy(dtype=np.float64)
    return windows if not np.isnan(score).any() else windows[~np.isnan(score)]


def paper_previous_scores(windows: pd.DataFrame) -> np.ndarray:
    """Per window: the score of the window just before it in its run's sequence (ordered by position, whatever
    frames lie between) when both are normal; NaN otherwise. An alarming window is suppressed at theta when this
    score is >= theta too."""
    return predecessor_scores(windows, sequence=True)


def paper_thresholds(score: np.ndarray) -> np.ndarray:
    """The 2020 scripts' thresholds: every 20th of the sorted scores, starting with the smallest."""
    return np.sort(np.asarray(score, dtype=np.float64))[::PAPER_SAMPLING]


def _rate(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """num / den, -1 where den is 0 (the scripts' convention)."""
    num, den = np.asarray(num, dtype=np.float64), np.asarray(den, dtype=np.float64)
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), -1.0)


def _trapezoid(x: np.ndarray, y: np.ndarray) -> float:
    """The trapezoid area over the points stably sorted by x, as the scripts' `_calc_auc` (but stable). It is
    what `sklearn.metrics.auc` returns on sorted x (np.trapezoid, tested), without its ~5 ms of argument checks."""
    order = np.argsort(x, kind="stable")
    return float(np.trapezoid(y[order], x[order]))


def _paper_points(score: np.ndarray, anomalous: np.ndarray, prev: np.ndarray) -> dict[str, np.ndarray]:
    t = paper_thresholds(score)
    return paper_points(t, counts_sorted(score, anomalous, prev, t))


def paper_points(t: np.ndarray, c: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The paper sweep's points from the counts at its thresholds `t`: theta, the counts, tpr, fpr, precision."""
    return {"theta": t, **{k: c[k] for k in ("tp", "fp", "tn", "fn")},
            "tpr": _rate(c["tp"], c["tp"] + c["fn"]), "fpr": _rate(c["fp"], c["fp"] + c["tn"]),
            "precision": _rate(c["tp"], c["tp"] + c["fp"])}


def paper_aucs_of_points(c: dict[str, np.ndarray]) -> tuple[float, float]:
    """(AUC-ROC, AUC-PRC) of the paper sweep's points (`paper_points`)."""
    return _trapezoid(c["fpr"], c["tpr"]), _trapezoid(c["tpr"], c["precision"])


def paper_curve(score: np.ndarray, anomalous: np.ndarray, prev: np.ndarray) -> pd.DataFrame:
    """The paper sweep on arrays: one row per threshold with theta, tp, fp, tn, fn, tpr, fpr, precision."""
    return pd.DataFrame(_paper_points(score, np.asarray(anomalous, dtype=bool), prev))


def paper_auc_arrays(score: np.ndarray, anomalous: np.ndarray, prev: np.ndarray) -> tuple[float | None, float | None]:
    """(AUC-ROC, AUC-PRC) under the paper protocol; None when a class is missing or there are < 2 thresholds."""
    anomalous = np.asarray(anomalous, dtype=bool)
    if len(score) <= PAPER_SAMPLING or anomalous.all() or not anomalous.any():
        return None, None
    return paper_aucs_of_points(_paper_points(score, anomalous, prev))


def paper_aucs(windows: pd.DataFrame) -> tuple[float | None, float | None]:
    """(AUC-ROC, AUC-PRC) of a window table under the paper protocol."""
    w = _scored(windows)
    return paper_auc_arrays(w["score"].to_numpy(dtype=np.float64), (w["kind"] == ANOMALOUS).to_numpy(),
                            paper_previous_scores(w))


def nominal_windows(unexpected: pd.DataFrame, nominal: pd.DataFrame) -> pd.DataFrame:
    """The nominal protocol's window table: the anomalous windows of the unexpected-condition runs and the normal
    windows of the nominal runs (their run names prefixed with `NOMINAL_PREFIX`)."""
    pos = unexpected[unexpected["kind"] == ANOMALOUS]
    neg = nominal[nominal["kind"] == NORMAL].assign(run=lambda d: NOMINAL_PREFIX + d["run"].astype(str))
    return pd.concat([pos, neg], ignore_index=True)


def no_suppression(windows: pd.DataFrame) -> np.ndarray:
    """The nominal protocol counts every alarming nominal window as an FP: nothing suppresses."""
    return np.full(len(windows), np.nan)


def protocol_previous(protocol: str, windows: pd.DataFrame) -> np.ndarray | None:
    """The suppression rule of a protocol for `counts_at`/`annotate` (None: the strict default)."""
    check_protocol(protocol)
    return {"strict": lambda w: None, "paper": paper_previous_scores, "nominal": no_suppression}[protocol](windows)


def check_protocol(protocol: str) -> None:
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown protocol {protocol!r}; choose from {', '.join(PROTOCOLS)}")


def protocol_table(protocol: str, unexpected: pd.DataFrame, nominal: pd.DataFrame | None = None) -> pd.DataFrame:
    """The window table a protocol counts: the unexpected runs' (strict, paper) or `nominal_windows` (nominal,
    which needs the nominal runs' windows: ValueError without them)."""
    check_protocol(protocol)
    if protocol != "nominal":
        return _scored(unexpected)
    if nominal is None:
        raise ValueError("the nominal protocol needs the nominal runs' windows")
    return nominal_windows(_scored(unexpected), _scored(nominal))


def protocol_aucs(protocol: str, table: pd.DataFrame) -> tuple[float | None, float | None]:
    """(AUC-ROC, AUC-PRC) of a protocol's window table (see `protocol_table`)."""
    check_protocol(protocol)
    return paper_aucs(table) if protocol == "paper" else auc_scores(table)


def protocol_auc_arrays(
    protocol: str, score: np.ndarray, anomalous: np.ndarray, prev: np.ndarray
) -> tuple[float | None, float | None]:
    """`protocol_aucs` on arrays (`prev` from `protocol_previous`, used by the paper protocol only)."""
    return paper_auc_arrays(score, anomalous, prev) if protocol == "paper" else auc_arrays(anomalous, score)


def protocol_metrics(protocol: str, table: pd.DataFrame, theta: float) -> dict[str, int | float | None]:
    """The metrics dict of a protocol's window table at theta: `METRIC_KEYS` then `f3` (None for null).

    Rates use None for a 0 denominator here (as every metrics dict does); -1 appears only inside the paper sweep.
    """
    check_protocol(protocol)
    if protocol == "strict":
        out = metrics_at(table, theta)
    else:
        counts = {k: int(v) for k, v in counts_at(table, float(theta), protocol_previous(protocol, table)).items()}
        n_anom = int((table["kind"] == ANOMALOUS).sum())
        out = assemble(counts, protocol_aucs(protocol, table), n_anom, len(table) - n_anom)
    out["f3"] = f_beta(out["precision"], out["tpr"], 3.0)
    return out
