"""The three protocols against naive loop-by-loop versions of their rules, on random window tables."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from naive_auc import ref_auc
from selforacle.evaluation.metrics import METRIC_KEYS
from selforacle.evaluation.protocols import (
    paper_aucs,
    paper_curve,
    paper_previous_scores,
    protocol_aucs,
    protocol_metrics,
    protocol_table,
)
from selforacle.labels import WINDOW_COLUMNS

A = 3  # frames per window in the generated tables


# -- naive references: one window at a time, in plain Python ------------------------------------------------------
def runs_of(rows):
    """rows (run, kind 'anomalous'/'normal', first_pos, score) -> {run: rows sorted by first_pos}."""
    out: dict = {}
    for r in rows:
        out.setdefault(r[0], []).append(r)
    return {run: sorted(ws, key=lambda w: w[2]) for run, ws in out.items()}


def naive_counts(rows, t, rule):
    """TP, FP, TN, FN at t; rule 'paper' (previous window in the sequence), 'strict' (previous normal window,
    adjacent) or 'none'."""
    tp = fp = tn = fn = 0
    for ws in runs_of(rows).values():
        last_normal = None
        for i, (_, kind, first, score) in enumerate(ws):
            if kind == "anomalous":
                tp, fn = tp + (score >= t), fn + (score < t)
                continue
            if score < t:
                tn += 1
            else:
                if rule == "paper":
                    suppressed = i > 0 and ws[i - 1][1] == "normal" and ws[i - 1][3] >= t
                elif rule == "strict":
                    suppressed = last_normal is not None and last_normal[2] + A == first and last_normal[3] >= t
                else:
                    suppressed = False
                fp += not suppressed
            last_normal = ws[i]
    return tp, fp, tn, fn


def minus_one(num, den):
    return num / den if den else -1.0


def trapezoid_sorted_by(x, y):
    order = sorted(range(len(x)), key=lambda i: x[i])  # Python's sort is stable
    return sum((x[order[i + 1]] - x[order[i]]) * (y[order[i]] + y[order[i + 1]]) / 2 for i in range(len(x) - 1))


def naive_paper(rows):
    thresholds = sorted(r[3] for r in rows)[::20]
    points = []
    for t in thresholds:
        tp, fp, tn, fn = naive_counts(rows, t, "paper")
        points.append((t, tp, fp, tn, fn, minus_one(tp, tp + fn), minus_one(fp, fp + tn), minus_one(tp, tp + fp)))
    tpr, fpr, prec = ([p[i] for p in points] for i in (5, 6, 7))
    return points, trapezoid_sorted_by(fpr, tpr), trapezoid_sorted_by(tpr, prec)


# -- random window tables ----------------------------------------------------------------------------------------
SCORES = st.one_of(st.integers(0, 6).map(float), st.floats(0, 10, allow_nan=False))  # ties and distinct values


def window_rows(max_windows=60, p_anomalous=0.2, prefix="r"):
    """Up to 4 runs of windows (run, kind, first_pos, score): mostly adjacent windows, some gaps."""
    window = st.tuples(st.floats(0, 1).map(lambda u: "anomalous" if u < p_anomalous else "normal"), SCORES,
                       st.sampled_from([0, 0, 0, 1, 7]))
    runs = st.lists(st.tuples(st.integers(0, 5), st.lists(window, max_size=max_windows)), min_size=1, max_size=4)

    def rows(drawn):
        out = []
        for run, (pos, windows) in enumerate(drawn):
            for kind, score, gap in windows:
                out.append((f"{prefix}{run}", kind, pos, score))
                pos += A + gap
        return out

    return runs.map(rows)


def frame_of(rows, seed=0):
    data = [(run, kind, first, first + A - 1, 10 * first, 10 * first + A - 1, score)
            for run, kind, first, score in rows]
    df = pd.DataFrame(data, columns=list(WINDOW_COLUMNS)).astype({"score": np.float64})
    return df.sample(frac=1, random_state=seed).reset_index(drop=True)  # any row order


def close(a, b):
    return (a is None and b is None) or (a is not None and b is not None and math.isclose(a, b, abs_tol=1e-9))


def both_classes(rows):
    kinds = {r[1] for r in rows}
    return kinds == {"anomalous", "normal"}


SETTINGS = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(window_rows(), st.integers(0, 2**16))
def test_paper_protocol_matches_the_naive_rules(rows, seed):
    w = frame_of(rows, seed)
    points, roc, prc = naive_paper(rows)
    curve = paper_curve(w["score"].to_numpy(), (w["kind"] == "anomalous").to_numpy(), paper_previous_scores(w))
    assert len(curve) == len(points)
    for got, want in zip(curve.itertuples(index=False), points, strict=True):
        assert (got.tp, got.fp, got.tn, got.fn) == want[1:5] and got.theta == want[0]
        assert all(math.isclose(g, x, abs_tol=1e-12) for g, x in zip((got.tpr, got.fpr, got.precision), want[5:],
                                                                      strict=True))
    got_roc, got_prc = paper_aucs(w)
    if both_classes(rows) and len(points) >= 2:
        assert close(got_roc, roc) and close(got_prc, prc)
    else:
        assert got_roc is None and got_prc is None


@SETTINGS
@given(window_rows(), st.floats(0, 10, allow_nan=False), st.sampled_from(["strict", "paper"]))
def test_counts_at_theta_match_the_naive_rules(rows, theta, protocol):
    w = frame_of(rows)
    got = protocol_metrics(protocol, protocol_table(protocol, w), theta)
    assert list(got) == [*METRIC_KEYS, "f3"]
    tp, fp, tn, fn = naive_counts(rows, theta, protocol)
    assert (got["tp"], got["fp"], got["tn"], got["fn"]) == (tp, fp, tn, fn)
    precision = tp / (tp + fp) if tp + fp else None
    recall = tp / (tp + fn) if tp + fn else None
    f3 = None if precision is None or recall is None else (
        0.0 if precision == recall == 0 else 10 * precision * recall / (9 * precision + recall))
    assert close(got["f3"], f3)


@SETTINGS
@given(window_rows())
def test_strict_aucs_match_the_naive_definitions(rows):
    w = frame_of(rows)
    roc, prc = protocol_aucs("strict", protocol_table("strict", w))
    if not both_classes(rows):
        assert roc is None and prc is None
        return
    pos = [r[3] for r in rows if r[1] == "anomalous"]
    neg = [r[3] for r in rows if r[1] == "normal"]
    want_roc, want_prc = ref_auc(pos, neg)
    assert close(roc, want_roc) and close(prc, want_prc)


@SETTINGS
@given(window_rows(max_windows=30, p_anomalous=0.5), window_rows(max_windows=30, p_anomalous=0.1, prefix="n"),
       st.floats(0, 10, allow_nan=False))
def test_nominal_protocol_matches_the_naive_rules(unexpected, nominal, theta):
    table = protocol_table("nominal", frame_of(unexpected, 1), frame_of(nominal, 2))
    pos = [r[3] for r in unexpected if r[1] == "anomalous"]
    neg = [r[3] for r in nominal if r[1] == "normal"]
    assert len(table) == len(pos) + len(neg)
    got = protocol_metrics("nominal", table, theta)
    tp, fn = sum(p >= theta for p in pos), sum(p < theta for p in pos)
    fp, tn = sum(q >= theta for q in neg), sum(q < theta for q in neg)  # every alarming nominal window is an FP
    assert (got["tp"], got["fp"], got["tn"], got["fn"]) == (tp, fp, tn, fn)
    assert (got["anomalous_windows"], got["normal_windows"]) == (len(pos), len(neg))
    if pos and neg:
        want_roc, want_prc = ref_auc(pos, neg)
        assert close(got["auc_roc"], want_roc) and close(got["auc_prc"], want_prc)
    else:
        assert got["auc_roc"] is None and got["auc_prc"] is None


def test_nominal_protocol_needs_the_nominal_windows():
    w = frame_of([("r", "normal", 0, 1.0), ("r", "anomalous", 3, 2.0)])
    with pytest.raises(ValueError, match="nominal runs"):
        protocol_table("nominal", w)
    with pytest.raises(ValueError, match="unknown protocol"):
        protocol_table("icse", w)


def worked_example():
    """The worked example of docs/evaluation.md: a fog run whose normal windows score 0.00, 0.05, .., 1.90 as the
    fog thickens, with anomalous windows (1.2 and 1.5) after the 15th and 25th, and a gap of 10 frames before the
    31st normal window; and a nominal run of 20 normal windows scoring 0.00 .. 0.38."""
    rows, pos = [], 0
    for i in range(39):
        pos += 10 if i == 30 else 0
        rows.append(("fog", "normal", pos, round(0.05 * i, 2)))
        pos += A
        if i in (14, 24):
            rows.append(("fog", "anomalous", pos, 1.2 if i == 14 else 1.5))
            pos += A
    nominal = [("nom", "normal", A * i, round(0.02 * i, 2)) for i in range(20)]
    return rows, nominal


def test_the_worked_example_of_the_docs():
    unexpected, nominal = worked_example()
    u, n = frame_of(unexpected), frame_of(nominal)
    got = {p: protocol_metrics(p, protocol_table(p, u, n), 1.0) for p in ("strict", "paper", "nominal")}
    want = {"strict": (55 / 78, 37 / 340, 3, 20), "nominal": (1.0, 1.0, 0, 20)}
    points, roc, prc = naive_paper(unexpected)
    assert [p[0] for p in points] == [0.0, 1.0, 1.9]
    assert [p[1:5] for p in points] == [(2, 3, 0, 0), (2, 2, 20, 0), (0, 1, 38, 2)]
    assert close(roc, (2 / 22 - 1 / 39) * 0.5 + (1 - 2 / 22)) and close(prc, 0.2)  # 0.25 with TPR ties reversed
    want["paper"] = (roc, prc, 2, 20)  # the gap keeps the 31st window an FP strictly; the paper suppresses it
    for p, (auc_roc, auc_prc, fp, tn) in want.items():
        assert close(got[p]["auc_roc"], auc_roc) and close(got[p]["auc_prc"], auc_prc), (p, got[p])
        assert (got[p]["tp"], got[p]["fn"], got[p]["fp"], got[p]["tn"]) == (2, 0, fp, tn), (p, got[p])


def test_paper_protocol_on_a_large_random_table():
    """Many thresholds (500 windows: 25), ties and suppression chains, against the naive sweep."""
    rng = np.random.default_rng(7)
    rows, pos = [], 0
    for i in range(500):
        kind = "anomalous" if rng.random() < 0.1 else "normal"
        rows.append((f"r{i // 120}", kind, pos, float(np.round(rng.gamma(2.0) + i / 200, 1))))
        pos += A + int(rng.integers(0, 2))
    w = frame_of(rows, 3)
    _, roc, prc = naive_paper(rows)
    got_roc, got_prc = paper_aucs(w)
    assert close(got_roc, roc) and close(got_prc, prc)
