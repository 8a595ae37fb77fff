"""The bootstrap over runs, the array AUCs against scikit-learn, and false alarms per minute of nominal driving."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.evaluation.bootstrap import bootstrap_ci
from selforacle.evaluation.metrics import auc_arrays, false_alarms_per_minute
from selforacle.evaluation.protocols import _trapezoid


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.one_of(st.integers(0, 5).map(float), st.floats(-5, 5))), min_size=2,
                max_size=80))
def test_array_aucs_equal_scikit_learn(items):
    from sklearn.metrics import average_precision_score, roc_auc_score

    y = np.array([a for a, _ in items])
    s = np.array([b for _, b in items])
    roc, prc = auc_arrays(y, s)
    if y.all() or not y.any():
        assert roc is None and prc is None
        return
    assert math.isclose(roc, roc_auc_score(y, s), abs_tol=1e-9)
    assert math.isclose(prc, average_precision_score(y, s), abs_tol=1e-9)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([-1.0, 0.0, 0.25, 0.5, 1.0]), st.floats(-1, 1)), min_size=2, max_size=30))
def test_trapezoid_is_sklearn_auc_on_stably_sorted_points(points):
    from sklearn.metrics import auc

    x = np.array([p[0] for p in points])
    y = np.array([p[1] for p in points])
    order = sorted(range(len(x)), key=lambda i: x[i])
    assert math.isclose(_trapezoid(x, y), auc(x[order], y[order]), abs_tol=1e-12)


def test_bootstrap_resamples_whole_groups_per_stratum_and_is_seeded():
    groups = np.repeat(["a", "b", "c", "n1", "n2"], [2, 3, 4, 5, 1])
    strata = np.where(np.char.startswith(groups, "n"), "nominal", "unexpected")
    value = np.repeat([1.0, 2.0, 3.0, 10.0, 20.0], [2, 3, 4, 5, 1])
    seen = []

    def stat(idx):
        drawn = pd.Series(groups[idx]).value_counts()
        sizes = {"a": 2, "b": 3, "c": 4, "n1": 5, "n2": 1}
        assert all(count % sizes[g] == 0 for g, count in drawn.items())  # whole groups only
        runs = {g: count // sizes[g] for g, count in drawn.items()}
        assert sum(v for g, v in runs.items() if g.startswith("n")) == 2  # 2 nominal runs per resample
        assert sum(v for g, v in runs.items() if not g.startswith("n")) == 3
        seen.append(len(idx))
        return value[idx].mean(), None

    ci = bootstrap_ci(groups, stat, strata=strata, resamples=200, seed=3)
    assert len(seen) == 200 and ci[1] is None
    lo, hi = ci[0]
    assert 1.0 <= lo < hi <= 20.0
    assert bootstrap_ci(groups, stat, strata=strata, resamples=200, seed=3) == ci  # same seed, same interval
    assert bootstrap_ci(["x"] * 4, lambda idx: (float(len(idx)),), resamples=20) == [(4.0, 4.0)]
    with pytest.raises(ValueError):
        bootstrap_ci(groups, stat, resamples=0)


def test_false_alarms_per_minute_counts_streak_starts():
    theta = 1.0
    a = pd.DataFrame({"run": "a", "frame": range(7), "misbehaviour": 0, "loss": [0, 2, 2, 0, 2, np.nan, 2]})
    b = pd.DataFrame({"run": "b", "frame": range(6), "misbehaviour": 0, "loss": [2, 2, 2, 2, 2, 2]})
    # a: streaks start at 1, 4 and 6 (an unscored frame ends a streak): 3 alarms in 7 frames at 7 fps = 1 s
    assert false_alarms_per_minute(a, theta, 7.0) == pytest.approx(180.0)
    # b: one alarm from the first frame, 6 frames at 12 fps = 0.5 s; both runs: 4 alarms in 1.5 s
    both = pd.concat([a, b])
    assert false_alarms_per_minute(both, theta, {"a": 7.0, "b": 12.0}) == pytest.approx(4 / 1.5 * 60)
    assert false_alarms_per_minute(b, 5.0, 12.0) == 0.0
    # with k = 2 the filtered score of a is [0, 1, 2, 1, 1, 2, 2]: one streak from frame 1
    assert false_alarms_per_minute(a, theta, 7.0, filter_k=2) == pytest.approx(60.0)


def test_protocol_cells_and_tables_of_the_report():
    from selforacle.evaluation.metrics import metrics_at
    from selforacle.evaluation.protocol_tables import protocol_cells
    from selforacle.labels import WINDOW_COLUMNS
    from selforacle.report.paper import comparison_markdown, why_they_differ
    from selforacle.report.tables import protocol_table_markdown

    rng = np.random.default_rng(0)

    def windows(prefix, runs, p_anom):
        rows = []
        for r in range(runs):
            for i in range(30):
                kind = "anomalous" if rng.random() < p_anom else "normal"
                rows.append((f"{prefix}{r}", kind, 3 * i, 3 * i + 2, 3 * i, 3 * i + 2,
                             rng.random() + i / 30 + (kind == "anomalous")))
        return pd.DataFrame(rows, columns=list(WINDOW_COLUMNS))

    u, n = windows("fog", 6, 0.1), windows("nom", 3, 0.0)
    cells = protocol_cells(u, n, {0.05: 1.2, 0.01: 1.6})
    strict = metrics_at(u, 1.2)
    assert cells["strict/auc_roc"] == strict["auc_roc"] and cells["strict/fp@0.05"] == strict["fp"]
    for p in ("strict", "paper", "nominal"):
        for key in ("auc_roc", "auc_prc"):
            assert 0.0 <= cells[f"{p}/{key}_lo"] <= cells[f"{p}/{key}_hi"] <= 1.0
    assert "nominal/auc_roc" not in protocol_cells(u, None, {0.05: 1.2})  # unavailable without nominal runs
    rows = [{"scope": "total", "monitor": "SAE", "nominal_fpr@0.05": 0.1, "nominal_fpr@0.01": 0.0, **cells}]
    table = protocol_table_markdown(rows, "paper", (0.05, 0.01))
    assert f"{cells['paper/auc_prc']:.3f} [{cells['paper/auc_prc_lo']:.2f}, {cells['paper/auc_prc_hi']:.2f}]" in table
    text = "\n".join(comparison_markdown(rows, pd.DataFrame()) + why_they_differ(rows, {"SAE": 0.5}))
    assert "| SAE |" in text and "0.312" in text and "SAE 50%" in text
