"""Counting at theta, FP suppression, the null rules and the AUCs on hand-made window tables."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from selforacle.evaluation.metrics import (
    METRIC_KEYS,
    annotate,
    counts_at,
    curves,
    evaluate_grid,
    evaluate_scores,
    frame_alarm_rate,
    metrics_at,
    metrics_sweep,
    rates,
)
from selforacle.labels import WINDOW_COLUMNS


def table(rows):
    """rows: (run, kind 'A'/'N', first_pos, score) with a = 3."""
    data = [
        (run, "anomalous" if k == "A" else "normal", f, f + 2, f, f + 2, float(s)) for run, k, f, s in rows
    ]
    return pd.DataFrame(data, columns=list(WINDOW_COLUMNS))


def test_consecutive_alarming_normal_windows_count_once():
    w = table([("r", "N", 0, 5), ("r", "N", 3, 5), ("r", "N", 6, 5), ("r", "N", 9, 0), ("r", "N", 12, 5)])
    got = annotate(w, 1.0)
    assert got["counted_as"].tolist() == ["fp", "suppressed", "suppressed", "tn", "fp"]
    assert got["alarm"].tolist() == [True, True, True, False, True]
    m = metrics_at(w, 1.0)
    assert (m["fp"], m["tn"], m["normal_windows"]) == (2, 1, 5)


def test_row_order_of_the_window_table_does_not_matter():
    w = table([("r", "N", 0, 5), ("r", "N", 3, 5), ("s", "N", 3, 5), ("r", "N", 6, 0), ("s", "N", 0, 5)])
    shuffled = w.iloc[[4, 2, 1, 3, 0]]
    assert annotate(shuffled, 1.0)["counted_as"].tolist() == ["fp", "suppressed", "suppressed", "tn", "fp"]
    assert metrics_at(shuffled, 1.0) == metrics_at(w, 1.0)


def test_suppression_needs_adjacency_and_the_same_run():
    # a gap of one frame between the windows, then a window of another run at the "next" position
    w = table([("r", "N", 0, 5), ("r", "N", 4, 5), ("s", "N", 7, 5), ("s", "N", 10, 5)])
    assert annotate(w, 1.0)["counted_as"].tolist() == ["fp", "fp", "fp", "suppressed"]


def test_previous_window_without_alarm_does_not_suppress_and_anomalous_never_suppressed():
    w = table([("r", "N", 0, 0), ("r", "N", 3, 5), ("r", "A", 10, 5), ("r", "N", 20, 5), ("r", "N", 23, 0.5)])
    assert annotate(w, 1.0)["counted_as"].tolist() == ["tn", "fp", "tp", "fp", "tn"]
    assert annotate(w, 5.0)["counted_as"].tolist() == ["tn", "fp", "tp", "fp", "tn"]  # score == theta alarms
    assert annotate(w, 5.5)["counted_as"].tolist() == ["tn", "tn", "fn", "tn", "tn"]


def test_counts_at_equals_annotate_for_every_threshold():
    rng = np.random.default_rng(3)
    rows, f = [], 0
    for _ in range(300):
        f += 3 if rng.random() < 0.7 else 5
        rows.append(("r" if f < 500 else "s", "A" if rng.random() < 0.2 else "N", f, rng.integers(0, 6)))
    w = table(rows)
    thetas = np.arange(-1, 8) / 1.0
    counts = counts_at(w, thetas)
    for i, theta in enumerate(thetas):
        got = annotate(w, theta)["counted_as"].value_counts()
        for key in ("tp", "fp", "tn", "fn", "suppressed"):
            assert counts[key][i] == got.get(key, 0), (theta, key)


def test_rates_null_rules():
    assert rates(0, 0, 0, 0) == {"tpr": None, "fpr": None, "precision": None, "f1": None}
    assert rates(0, 3, 1, 2) == {"tpr": 0.0, "fpr": 0.75, "precision": 0.0, "f1": 0.0}
    r = rates(2, 0, 5, 0)
    assert (r["tpr"], r["fpr"], r["precision"], r["f1"]) == (1.0, 0.0, 1.0, 1.0)
    r = rates(0, 0, 4, 3)  # no alarms: precision undefined, hence F1 too
    assert r["precision"] is None and r["f1"] is None and r["tpr"] == 0.0
    r = rates(3, 1, 1, 1)
    assert r["f1"] == pytest.approx(2 * 0.75 * 0.75 / 1.5)


def test_auc_null_when_a_class_is_missing_and_uses_all_windows():
    only_normal = table([("r", "N", 0, 1), ("r", "N", 3, 2)])
    m = metrics_at(only_normal, 1.5)
    assert m["auc_roc"] is None and m["auc_prc"] is None and m["tpr"] is None and m["f1"] is None
    assert list(m) == list(METRIC_KEYS)
    # the suppressed window (score 4) still takes part in the AUCs: anomalous 3 ranks below it
    w = table([("r", "N", 0, 4), ("r", "N", 3, 4), ("r", "A", 10, 3), ("r", "N", 20, 1)])
    m = metrics_at(w, 2)
    assert m["fp"] == 1 and m["tn"] == 1 and m["normal_windows"] == 3
    assert m["auc_roc"] == pytest.approx(1 / 3)
    assert m["auc_prc"] == pytest.approx(1 / 3)


def test_empty_table_gives_zero_counts_and_nulls():
    m, w = evaluate_scores(pd.DataFrame({"frame": [], "misbehaviour": [], "loss": []}), 1.0)
    assert len(w) == 0
    assert (m["tp"], m["fp"], m["tn"], m["fn"], m["anomalous_windows"], m["normal_windows"]) == (0,) * 6
    assert all(m[k] is None for k in ("tpr", "fpr", "precision", "f1", "auc_roc", "auc_prc"))


def test_evaluate_scores_end_to_end_types_and_counted_column():
    n = 400
    m = np.zeros(n, int)
    m[200:205] = 1
    loss = np.full(n, 0.1)
    loss[130] = 2.0  # inside the anomalous window [120,149]
    loss[10] = 2.0  # normal window [0,29]
    df = pd.DataFrame({"frame": np.arange(n)[::-1], "misbehaviour": m[::-1], "loss": loss[::-1]})
    metrics, windows = evaluate_scores(df, 1.0)
    assert (metrics["tp"], metrics["fn"], metrics["fp"], metrics["tn"]) == (1, 0, 1, 4)
    assert all(type(metrics[k]) is int for k in ("tp", "fp", "tn", "fn", "anomalous_windows", "normal_windows"))
    assert metrics["auc_roc"] == pytest.approx(1 - 0.5 / 5)  # tie with one normal window
    assert set(windows.columns) >= {"alarm", "counted_as", "first_frame", "last_frame"}
    # filter k=20 spreads each spike over the next 20 frames; in [120,149] the mean peaks at (2 + 19 * 0.1) / 20
    metrics_k, _ = evaluate_scores(df, 0.19, filter_k=20)
    assert metrics_k["tp"] == 1 and metrics_k["fp"] == 1


def test_sweep_and_grid_agree_with_single_evaluations():
    rng = np.random.default_rng(5)
    n = 1500
    m = (rng.random(n) < 0.004).astype(int)
    df = pd.DataFrame({"run": ["x"] * 700 + ["y"] * 800, "frame": np.arange(n), "misbehaviour": m,
                       "loss": rng.random(n)})
    thetas = [0.2, 0.5, 0.9, 0.97]
    grid = evaluate_grid(df, thetas, reactions=[10, 50], filter_ks=[1, 3])
    assert list(grid.columns) == ["filter_k", "reaction", "theta", *METRIC_KEYS]
    for row in grid.itertuples(index=False):
        single, _ = evaluate_scores(df, row.theta, reaction=row.reaction, filter_k=row.filter_k)
        for key in METRIC_KEYS:
            g = getattr(row, key)
            if single[key] is None:
                assert g is None or np.isnan(g)
            else:
                assert g == pytest.approx(single[key], abs=1e-12)
    sweep = metrics_sweep(evaluate_scores(df, 0.5)[1], thetas)
    assert sweep["tp"].tolist() == grid[(grid.filter_k == 1) & (grid.reaction == 50)]["tp"].tolist()


def test_nan_theta_rejected():
    with pytest.raises(ValueError):
        evaluate_scores(pd.DataFrame({"frame": [0], "misbehaviour": [0], "loss": [1.0]}), float("nan"))


def test_frame_alarm_rate_counts_frames_with_a_defined_score():
    df = pd.DataFrame({"run": ["a"] * 4 + ["b"] * 3, "frame": [0, 1, 2, 3, 0, 1, 2],
                       "misbehaviour": [0] * 7, "loss": [np.nan, 1.0, 3.0, 1.0, 5.0, np.nan, 0.0]})
    assert frame_alarm_rate(df, 2.0) == pytest.approx(2 / 5)
    # k=2: a -> [nan, 1, 2, 2], b -> [5, 5, 0] (no mixing across runs): 4 of 6 >= 2
    assert frame_alarm_rate(df, 2.0, filter_k=2) == pytest.approx(4 / 6)
    assert frame_alarm_rate(df.assign(loss=np.nan), 2.0) is None


def test_curves_match_the_aucs():
    w = table([("r", "N", 0, 4), ("r", "N", 3, 1), ("r", "A", 10, 3), ("r", "N", 20, 2), ("r", "A", 30, 5)])
    roc, pr = curves(w)
    m = metrics_at(w, 0)
    assert np.trapezoid(roc["tpr"], roc["fpr"]) == pytest.approx(m["auc_roc"])
    ap = -np.sum(np.diff(pr["recall"]) * pr["precision"].to_numpy()[:-1])
    assert ap == pytest.approx(m["auc_prc"])
    roc, pr = curves(table([("r", "N", 0, 4)]))
    assert len(roc) == len(pr) == 0
