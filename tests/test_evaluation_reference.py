"""Property test: the vectorised evaluation equals a naive frame-by-frame reference written from the issue's rules."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from naive_auc import ref_auc
from selforacle.evaluation.metrics import METRIC_KEYS, evaluate_grid, evaluate_scores


def ref_run_windows(m, e, a, r, h, k):
    """Rules 1-6 for one run, loop by loop: [(kind, first, last, score or None)] in position order. The filter
    begins again at each restart: the last flagged frame of an episode that more frames follow."""
    n = len(m)
    restarts = [t for t in range(n - 1) if m[t] and not m[t + 1]]
    s = []
    for t in range(n):
        begin = max([0, t - k + 1, *(u for u in restarts if u <= t)])
        vals = [e[j] for j in range(begin, t + 1) if not math.isnan(e[j])]
        s.append(sum(vals) / len(vals) if vals else None)
    eps = []
    t = 0
    while t < n:
        if m[t]:
            u = t
            while u + 1 < n and m[u + 1]:
                u += 1
            eps.append((t, u))
            t = u + 1
        else:
            t += 1
    heal = [False] * n
    for _, u in eps:
        for j in range(u + 1, min(u + h, n - 1) + 1):
            if not m[j]:
                heal[j] = True
    before = [False] * n
    windows = []
    for ti, _ in eps:
        for j in range(max(0, ti - r - a), ti):
            before[j] = True
        if ti >= r + a and all(not m[j] and not heal[j] for j in range(ti - r - a, ti)):
            windows.append(("anomalous", ti - r - a, ti - r - 1))
    ok = [not m[t] and not heal[t] and not before[t] and t < n - r - a for t in range(n)]
    t = 0
    while t < n:
        if ok[t]:
            p = t
            while t + 1 < n and ok[t + 1]:
                t += 1
            q = t
            end = q
            while end - a + 1 >= p:
                windows.append(("normal", end - a + 1, end))
                end -= a
        t += 1
    windows.sort(key=lambda w: w[1])
    out = []
    for kind, f, last in windows:
        vals = [s[j] for j in range(f, last + 1) if s[j] is not None]
        out.append((kind, f, last, max(vals) if vals else None))
    return out


def ref_counts(runs_windows, theta):
    """Rule 7, window by window (unscored windows never count and never alarm)."""
    c = {"tp": 0, "fp": 0, "tn": 0, "fn": 0}
    for windows in runs_windows:
        prev = None
        for kind, f, last, score in windows:
            alarm = score is not None and score >= theta
            if kind == "anomalous":
                if score is not None:
                    c["tp" if alarm else "fn"] += 1
                continue
            if score is not None:
                if not alarm:
                    c["tn"] += 1
                elif not (prev is not None and prev[2] == f - 1 and prev[3] is not None and prev[3] >= theta):
                    c["fp"] += 1
            prev = (kind, f, last, score)
    return c


def ref_metrics(runs, theta, a, r, h, k):
    runs_windows = [ref_run_windows(m, e, a, r, h, k) for m, e in runs]
    c = ref_counts(runs_windows, theta)
    tp, fp, tn, fn = c["tp"], c["fp"], c["tn"], c["fn"]
    tpr = tp / (tp + fn) if tp + fn else None
    fpr = fp / (fp + tn) if fp + tn else None
    precision = tp / (tp + fp) if tp + fp else None
    if tpr is None or precision is None:
        f1 = None
    else:
        f1 = 0.0 if precision + tpr == 0 else 2 * precision * tpr / (precision + tpr)
    scored = [w for ws in runs_windows for w in ws if w[3] is not None]
    pos = [w[3] for w in scored if w[0] == "anomalous"]
    neg = [w[3] for w in scored if w[0] == "normal"]
    roc, prc = ref_auc(pos, neg)
    return {
        "tp": tp, "fp": fp, "tn": tn, "fn": fn, "tpr": tpr, "fpr": fpr, "precision": precision, "f1": f1,
        "auc_roc": roc, "auc_prc": prc, "anomalous_windows": len(pos), "normal_windows": len(neg),
    }, runs_windows


def assert_same(got, want):
    assert list(got) == list(METRIC_KEYS)
    for key in METRIC_KEYS:
        g, w = got[key], want[key]
        if w is None:
            assert g is None or (isinstance(g, float) and math.isnan(g)), (key, g)
        elif isinstance(w, int):
            assert g == w, (key, g, w)
        else:
            assert g is not None and abs(g - w) <= 1e-9, (key, g, w)


@st.composite
def study(draw):
    """1-3 runs with bursty misbehaviour, tied scores, unscored frames, shuffled rows and gappy frame numbers."""
    a = draw(st.integers(1, 12))
    r = draw(st.integers(0, 15))
    h = draw(st.integers(0, 20))
    k = draw(st.integers(1, 5))
    runs, rows = [], []
    for run in range(draw(st.integers(1, 3))):
        # block lengths near the boundaries of the rules (h, r + a, a) as well as arbitrary ones
        edges = st.sampled_from(sorted({max(1, x) for x in (h - 1, h, h + 1, r + a - 1, r + a, r + a + 1, a, a + 1)}))
        blocks = draw(st.lists(st.tuples(st.booleans(), st.one_of(st.integers(1, 45), edges)), max_size=10))
        m = [flag for flag, length in blocks for _ in range(length)]
        n = len(m)
        raw = draw(st.lists(st.one_of(st.none(), st.integers(0, 6)), min_size=n, max_size=n))
        e = [math.nan if v is None else v / 4 for v in raw]
        gaps = draw(st.lists(st.integers(1, 3), min_size=n, max_size=n))
        frames = np.cumsum(gaps) + draw(st.integers(-5, 5))
        runs.append((m, e))
        rows += [(str(run * 7), int(f), int(mm), ee) for f, mm, ee in zip(frames, m, e, strict=True)]
    order = draw(st.permutations(range(len(rows))))
    df = pd.DataFrame([rows[i] for i in order], columns=["run", "frame", "misbehaviour", "loss"])
    theta = draw(st.integers(0, 7)) / 4
    return df, runs, theta, a, r, h, k


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(study())
def test_evaluate_scores_matches_naive_reference(case):
    df, runs, theta, a, r, h, k = case
    got, windows = evaluate_scores(df, theta, window=a, reaction=r, healing=h, filter_k=k)
    want, runs_windows = ref_metrics(runs, theta, a, r, h, k)
    assert_same(got, want)
    expected = [
        (str(i * 7), kind, f, last) + (score,)
        for i, ws in enumerate(runs_windows)
        for kind, f, last, score in ws
        if score is not None
    ]
    assert len(windows) == len(expected)
    for row, (run, kind, f, last, score) in zip(windows.itertuples(), expected, strict=True):
        assert (row.run, row.kind, row.first_pos, row.last_pos) == (run, kind, f, last)
        assert abs(row.score - score) <= 1e-9
    counted = windows["counted_as"].value_counts().to_dict()
    for key in ("tp", "fp", "tn", "fn"):
        assert counted.get(key, 0) == want[key]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(study(), st.lists(st.integers(0, 7), min_size=1, max_size=4))
def test_grid_matches_reference_at_every_point(case, theta_steps):
    df, runs, _, a, r, h, k = case
    thetas = [x / 4 for x in theta_steps]
    grid = evaluate_grid(df, thetas, reactions=[r, r + 3], filter_ks=[1, k], window=a, healing=h)
    assert len(grid) == 4 * len(thetas)
    for row in grid.itertuples(index=False):
        want, _ = ref_metrics(runs, row.theta, a, int(row.reaction), h, int(row.filter_k))
        got = {key: getattr(row, key) for key in METRIC_KEYS}
        got = {key: (None if isinstance(v, float) and math.isnan(v) else v) for key, v in got.items()}
        assert_same(got, want)
