"""Count labelled windows at a threshold and compute the paper's metrics (section 5.5.2; docs/evaluation.md, rules 6-8).

A window raises an alarm by the rule of `selforacle.alarms` (score at or above theta). Anomalous windows are TP (alarm) or FN. Normal windows, in
order within a run, are TN (no alarm) or FP (alarm), except that an alarming normal window whose predecessor is a
normal window ending on the frame just before it that also alarmed is not counted ("suppressed": the
self-healing is already running). AUC-ROC and AUC-PRC use all windows (no suppression), anomalous = 1.

Everything here works on window tables (see `selforacle.labels.WINDOW_COLUMNS`). Sweeps over many
thresholds are vectorised with sorted scores (`counts_at`, `metrics_sweep`); `evaluate_grid` also sweeps the
reaction period and the filter k, labelling each run once per reaction and filtering once per k.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence

import numpy as np
import pandas as pd

from selforacle.alarms import alarms, count_alarms
from selforacle.evaluation.labelling import label_scores
from selforacle.evaluation.scores_io import check_scores, split_runs
from selforacle.labels import (
    ANOMALOUS,
    NORMAL,
    check_params,
    label_run,
    score_windows,
    windows_table,
)
from selforacle.restarts import filtered

#: The keys of a metrics dict / the JSON of `selforacle evaluate`, in order.
METRIC_KEYS: tuple[str, ...] = (
    "tp", "fp", "tn", "fn", "tpr", "fpr", "precision", "f1", "auc_roc", "auc_prc",
    "anomalous_windows", "normal_windows",
)
#: Values of the `counted_as` column of an annotated window table.
COUNTED_AS: tuple[str, ...] = ("tp", "fn", "tn", "fp", "suppressed")


def previous_normal_scores(windows: pd.DataFrame) -> np.ndarray:
    """Per window: the score of the normal window right before it if both are normal, in the same run and
    adjacent (it ends on the frame just before this one starts); NaN otherwise."""
    return predecessor_scores(windows, sequence=False)


def predecessor_scores(windows: pd.DataFrame, *, sequence: bool) -> np.ndarray:
    """Per normal window, the score of the window whose alarm suppresses its own; NaN where none does.

    sequence=False (strict, rule 7): the previous normal window of the run, if adjacent. sequence=True (the 2020
    scripts): the previous window of the run's sequence, whatever frames lie between, if it is normal.
    """
    n = len(windows)
    out = np.full(n, np.nan)
    if n < 2:
        return out
    run = pd.factorize(windows["run"].to_numpy(dtype=object))[0]
    normal = (windows["kind"] == NORMAL).to_numpy()
    first = windows["first_pos"].to_numpy()
    last = windows["last_pos"].to_numpy()
    score = windows["score"].to_numpy(dtype=np.float64)
    order = np.lexsort((first, run))  # by run, then position, whatever order the table came in
    idx = order if sequence else order[normal[order]]  # strict: the previous *normal* window is the candidate
    if len(idx) < 2:
        return out
    cur, prev = idx[1:], idx[:-1]
    ok = run[cur] == run[prev]
    ok &= (normal[cur] & normal[prev]) if sequence else (last[prev] + 1 == first[cur])
    out[cur[ok]] = score[prev[ok]]
    return out


def annotate(windows: pd.DataFrame, theta: float, previous: np.ndarray | None = None) -> pd.DataFrame:
    """Copy of a window table with `alarm` (`selforacle.alarms.alarms`) and `counted_as` (tp, fn, tn, fp or suppressed).

    `previous` (per window: the score whose alarm suppresses it, NaN for none) defaults to
    `previous_normal_scores`; the paper protocol passes its own rule, the nominal protocol all NaN.
    """
    out = windows.copy()
    score = out["score"].to_numpy(dtype=np.float64)
    alarm = alarms(score, theta)
    anomalous = (out["kind"] == ANOMALOUS).to_numpy()
    prev = previous_normal_scores(out) if previous is None else np.asarray(previous, dtype=np.float64)
    suppressed = ~anomalous & alarm & alarms(prev, theta)
    counted = np.where(anomalous, np.where(alarm, "tp", "fn"), np.where(alarm, "fp", "tn")).astype(object)
    counted[suppressed] = "suppressed"
    out["alarm"] = alarm
    out["counted_as"] = counted
    return out


def counts_at(
    windows: pd.DataFrame, thetas: float | Sequence[float] | np.ndarray, previous: np.ndarray | None = None
) -> dict[str, np.ndarray]:
    """TP, FP, TN, FN and suppressed counts for each theta (arrays shaped like `thetas`), vectorised.

    A normal window is suppressed when it and its `previous` score (default `previous_normal_scores`) are both
    alarm at theta; see `annotate`.
    """
    t = np.asarray(thetas, dtype=np.float64)
    score = windows["score"].to_numpy(dtype=np.float64)
    anomalous = (windows["kind"] == ANOMALOUS).to_numpy()
    prev = previous_normal_scores(windows) if previous is None else np.asarray(previous, dtype=np.float64)
    return counts_sorted(score, anomalous, prev, t)


def counts_sorted(score: np.ndarray, anomalous: np.ndarray, prev: np.ndarray, t: np.ndarray) -> dict[str, np.ndarray]:
    """`counts_at` on arrays (scores, anomalous flags, suppressing scores), one sort per class."""
    anom = np.sort(score[anomalous])
    norm = np.sort(score[~anomalous])
    has_prev = ~anomalous & ~np.isnan(prev)
    pair = np.sort(np.minimum(score[has_prev], prev[has_prev]))  # suppressed iff both alarm
    tp = count_alarms(anom, t)
    alarmed = count_alarms(norm, t)
    suppressed = count_alarms(pair, t)
    return {
        "tp": tp, "fn": len(anom) - tp, "fp": alarmed - suppressed, "tn": len(norm) - alarmed,
        "suppressed": suppressed,
    }


def _ratio(num: int, den: int) -> float | None:
    return num / den if den > 0 else None


def f_beta(precision: float | None, recall: float | None, beta: float = 1.0) -> float | None:
    """F-beta = (1+b^2)PR / (b^2 P + R), recall weighted b times: 0 when P = R = 0, None when either is None."""
    if precision is None or recall is None:
        return None
    b2 = beta * beta
    den = b2 * precision + recall
    return 0.0 if den == 0 else (1 + b2) * precision * recall / den


def rates(tp: int, fp: int, tn: int, fn: int) -> dict[str, float | None]:
    """TPR, FPR, precision (None when the denominator is 0) and F1 (0 when precision = TPR = 0, None if either is)."""
    tpr, fpr, precision = _ratio(tp, tp + fn), _ratio(fp, fp + tn), _ratio(tp, tp + fp)
    return {"tpr": tpr, "fpr": fpr, "precision": precision, "f1": f_beta(precision, tpr)}


def auc_scores(windows: pd.DataFrame) -> tuple[float | None, float | None]:
    """(AUC-ROC, AUC-PRC) of the window scores, anomalous = 1, over all windows; None when a class is missing."""
    return auc_arrays((windows["kind"] == ANOMALOUS).to_numpy(), windows["score"].to_numpy(dtype=np.float64))


def auc_arrays(anomalous: np.ndarray, score: np.ndarray) -> tuple[float | None, float | None]:
    """`auc_scores` on arrays: the values of scikit-learn's roc_auc_score and average_precision_score (anomalous
    = 1; tested equal to 1e-9), computed from one sort so that a bootstrap can afford hundreds of them."""
    y = np.asarray(anomalous, dtype=bool)
    n_pos = int(y.sum())
    if len(y) == 0 or n_pos in (0, len(y)):
        return None, None
    score = np.asarray(score, dtype=np.float64)
    order = np.argsort(-score)  # ties need no order: only the last window of each distinct score is used
    s, hits = score[order], y[order]
    last = np.flatnonzero(np.concatenate([s[1:] != s[:-1], [True]]))  # the last window of each distinct score
    tps = np.cumsum(hits)[last].astype(np.float64)
    return aucs_from_cumulative(tps, (last + 1) - tps, n_pos, len(y))


def aucs_from_cumulative(tps: np.ndarray, fps: np.ndarray, n_pos: int, n: int) -> tuple[float, float]:
    """(AUC-ROC, AUC-PRC) from the anomalous and normal counts at or above each distinct score, highest score
    first (`auc_arrays`, and the bootstrap's resamples: `selforacle.evaluation.resampled_aucs`)."""
    tp0, fp0 = np.concatenate([[0.0], tps[:-1]]), np.concatenate([[0.0], fps[:-1]])
    roc = float(np.sum((fps - fp0) * (tps + tp0)) / 2 / (n_pos * (n - n_pos)))
    prc = float(np.sum((tps - tp0) / n_pos * tps / (tps + fps)))
    return roc, prc


def assemble(counts: dict[str, int], aucs: tuple[float | None, float | None], n_anom: int, n_norm: int) -> dict:
    """The metrics dict (`METRIC_KEYS`) from counts at one theta, the two AUCs and the window totals."""
    tp, fp, tn, fn = (int(counts[k]) for k in ("tp", "fp", "tn", "fn"))
    return {
        "tp": tp, "fp": fp, "tn": tn, "fn": fn, **rates(tp, fp, tn, fn),
        "auc_roc": aucs[0], "auc_prc": aucs[1], "anomalous_windows": n_anom, "normal_windows": n_norm,
    }


def metrics_sweep(windows: pd.DataFrame, thetas: Iterable[float]) -> pd.DataFrame:
    """One row per theta: `theta` and the `METRIC_KEYS` (null = NaN; AUCs are threshold-free, equal on every row).

    The window table may come in any row order: adjacency is found by run and position.
    """
    t = np.asarray(list(thetas), dtype=np.float64)
    counts = counts_at(windows, t)
    aucs = auc_scores(windows)
    n_anom = int((windows["kind"] == ANOMALOUS).sum())
    n_norm = len(windows) - n_anom
    rows = [
        {"theta": float(theta), **assemble({k: v[i] for k, v in counts.items()}, aucs, n_anom, n_norm)}
        for i, theta in enumerate(t)
    ]
    return pd.DataFrame(rows, columns=["theta", *METRIC_KEYS])


def metrics_at(windows: pd.DataFrame, theta: float) -> dict[str, int | float | None]:
    """The metrics dict (exactly `METRIC_KEYS`, None for null) of a window table at threshold theta."""
    return _metrics_dict(windows, _check_theta(theta))


def evaluate_scores(
    df: pd.DataFrame,
    theta: float,
    window: int = 30,
    reaction: int = 50,
    healing: int = 60,
    filter_k: int = 1,
) -> tuple[dict[str, int | float | None], pd.DataFrame]:
    """Evaluate a scores table (columns run (optional), frame, misbehaviour, loss) at threshold theta.

    Returns the metrics dict (`METRIC_KEYS`) and the annotated window table (`WINDOW_COLUMNS` + alarm,
    counted_as). Raises `DataError` on malformed scores, ValueError on bad parameters.
    """
    theta = _check_theta(theta)
    windows = label_scores(check_scores(df), window=window, reaction=reaction, healing=healing, filter_k=filter_k)
    metrics = _metrics_dict(windows, theta)
    return metrics, annotate(windows, theta)


def _check_theta(theta: float) -> float:
    value = float(theta)
    if np.isnan(value):
        raise ValueError("threshold theta must be a number, got NaN")
    return value


def _metrics_dict(windows: pd.DataFrame, theta: float) -> dict[str, int | float | None]:
    counts = {k: int(v) for k, v in counts_at(windows, theta).items()}
    n_anom = int((windows["kind"] == ANOMALOUS).sum())
    return assemble(counts, auc_scores(windows), n_anom, len(windows) - n_anom)


def evaluate_grid(
    df: pd.DataFrame,
    thetas: Iterable[float],
    *,
    reactions: Iterable[int] = (50,),
    filter_ks: Iterable[int] = (1,),
    window: int = 30,
    healing: int = 60,
) -> pd.DataFrame:
    """Metrics for every (filter_k, reaction, theta): columns filter_k, reaction, theta, then `METRIC_KEYS`.

    Each run is labelled once per reaction and filtered once per k, and thresholds are swept on sorted scores,
    so a grid of thousands of points costs little more than one evaluation.
    """
    t = [_check_theta(x) for x in thetas]
    out = []
    for k, r, windows in grid_windows(df, reactions=reactions, filter_ks=filter_ks, window=window, healing=healing):
        sweep = metrics_sweep(windows, t)
        sweep.insert(0, "reaction", r)
        sweep.insert(0, "filter_k", k)
        out.append(sweep)
    if not out:
        return pd.DataFrame(columns=["filter_k", "reaction", "theta", *METRIC_KEYS])
    return pd.concat(out, ignore_index=True)


def grid_windows(
    df: pd.DataFrame,
    *,
    reactions: Iterable[int] = (50,),
    filter_ks: Iterable[int] = (1,),
    window: int = 30,
    healing: int = 60,
) -> Iterator[tuple[int, int, pd.DataFrame]]:
    """(filter_k, reaction, window table) for every k and reaction, k outermost; each run labelled once per
    reaction and filtered once per k."""
    reactions, filter_ks = [int(r) for r in reactions], [int(k) for k in filter_ks]
    for r in reactions:
        for k in filter_ks:
            check_params(window, r, healing, k)
    runs = split_runs(check_scores(df))
    labels = {
        (run, r): label_run(rows["misbehaviour"].to_numpy(), window=window, reaction=r, healing=healing)
        for run, rows in runs
        for r in reactions
    }
    for k in filter_ks:
        scored = {run: filtered(rows["loss"].to_numpy(), k, rows["misbehaviour"].to_numpy()) for run, rows in runs}
        for r in reactions:
            yield k, r, windows_table((run, labels[run, r], score_windows(scored[run], labels[run, r]),
                                       rows["frame"].to_numpy()) for run, rows in runs)


def _nominal_alarms(df: pd.DataFrame, theta: float, filter_k: int) -> Iterator[tuple[str, int, np.ndarray, np.ndarray]]:
    """Per run of a scores table: (run, frames, alarm flags (`alarms`), flags of a defined filtered score)."""
    theta = _check_theta(theta)
    check_params(1, 0, 0, filter_k)
    for run, rows in split_runs(check_scores(df)):
        s = filtered(rows["loss"].to_numpy(), filter_k, rows["misbehaviour"].to_numpy())
        yield run, len(s), alarms(s, theta), ~np.isnan(s)


def frame_alarm_rate(df: pd.DataFrame, theta: float, *, filter_k: int = 1) -> float | None:
    """Fraction of frames with a defined filtered score that raise an alarm at theta (the direct check of epsilon on
    nominal runs); None when no frame has a defined score."""
    alarmed = defined = 0
    for _, _, alarm, ok in _nominal_alarms(df, theta, filter_k):
        defined += int(ok.sum())
        alarmed += int(alarm.sum())
    return alarmed / defined if defined else None


def false_alarms_per_minute(
    df: pd.DataFrame, theta: float, fps: float | Mapping[str, float], *, filter_k: int = 1
) -> float | None:
    """Alarms per minute of driving on (nominal) runs: an alarm is the start of a streak of frames with filtered
    score >= theta (a frame without a defined score ends a streak); minutes = frames / fps / 60, with `fps` one
    rate or one per run name. None when the runs have no frames."""
    streaks, minutes = 0, 0.0
    for run, n, alarm, _ in _nominal_alarms(df, theta, filter_k):
        streaks += int(alarm[0]) + int(np.count_nonzero(alarm[1:] & ~alarm[:-1])) if n else 0
        minutes += n / float(fps[run] if isinstance(fps, Mapping) else fps) / 60.0
    return streaks / minutes if minutes > 0 else None


def curves(windows: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """ROC (fpr, tpr, threshold) and precision-recall (precision, recall, threshold) points of the window scores,
    from sklearn's `roc_curve` / `precision_recall_curve`; both empty when a class is missing."""
    from sklearn.metrics import precision_recall_curve, roc_curve

    y = (windows["kind"] == ANOMALOUS).to_numpy().astype(int)
    if len(y) == 0 or y.min() == y.max():
        return (pd.DataFrame(columns=["fpr", "tpr", "threshold"]),
                pd.DataFrame(columns=["precision", "recall", "threshold"]))
    score = windows["score"].to_numpy(dtype=np.float64)
    fpr, tpr, roc_t = roc_curve(y, score)
    precision, recall, pr_t = precision_recall_curve(y, score)
    roc = pd.DataFrame({"fpr": fpr, "tpr": tpr, "threshold": roc_t})
    pr = pd.DataFrame({"precision": precision, "recall": recall,
                       "threshold": np.concatenate([pr_t, [np.nan]])})  # the last point (recall 0) has none
    return roc, pr
