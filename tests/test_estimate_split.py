"""The estimate against the driven loop: each open-loop misbehaviour split as the estimate counts it, beside the
driven run's, and the report's account of a point where the estimate does not hold."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.evaluation.estimate_split import (
    SPLIT_COLUMNS,
    driven_counts,
    estimate_split,
    first_episode,
    open_split,
)
from selforacle.evaluation.safety_cost import RunTruth, estimate_curve
from selforacle.report.closed_loop import safety_cost_markdown
from selforacle.report.estimate_split import false_within

SETUP = {"healing_frames": 10, "window": 30, "reaction": 50, "takeover_s": 1.5}  # takeover: 18 frames at 12 fps


def test_each_misbehaviour_is_prevented_too_late_or_outside_every_episode():
    alarm, misbehaviour = np.zeros(400, dtype=bool), np.zeros(400, dtype=bool)
    misbehaviour[[100, 200, 300]] = True
    alarm[60:101] = True   # an episode from 40 frames before the first: prevented
    alarm[195:201] = True  # from 5 frames before the second: too late
    assert open_split(alarm, misbehaviour, healing=10, takeover=18) == (1, 1, 1)


def test_the_driven_counts_split_a_log_at_its_first_episode():
    log = pd.DataFrame({"healing": [0, 1, 0, 1, 1, 1, 1, 0, 0, 0], "fallback": [0, 0, 0, 0, 0, 1, 1, 0, 0, 0],
                        "misbehaviour": [1, 0, 0, 1, 1, 0, 1, 0, 1, 1]})
    assert driven_counts(log) == {"first_episode": 1, "driven_before": 1, "driven_after_slowing": 1,
                                  "driven_after_handed_over": 1, "driven_after_driving": 1}
    assert first_episode(np.zeros(5, dtype=bool)) == 5
    calm = driven_counts(log.assign(healing=0, fallback=0))
    assert calm["first_episode"] == 10 and calm["driven_before"] == 4 and calm["driven_after_driving"] == 0


def _study(loss: np.ndarray, misbehaviour: np.ndarray, counts: dict[str, int]):
    n = len(loss)
    truth = {1: RunTruth("fog", 12.0, misbehaviour, np.linspace(0, 1, n))}
    scores = {"k": pd.DataFrame({"setting_id": 1, "frame": np.arange(n), "loss": loss})}
    driven = pd.DataFrame([{"action": "handover", "monitor": "K", "kind": "k", "epsilon": 0.05, "model": "dave2",
                            "track": "lake", "condition": "fog", "direction": "normal", **counts}])
    return scores, {"k": ("K", 1, {0.05: 1.0})}, truth, driven, {("dave2", "lake", "fog", "normal"): 1}


def test_the_split_of_a_point_counts_its_runs_and_both_gains():
    m = np.zeros(400, dtype=bool)
    m[[30, 100, 200, 300]] = True
    loss = np.zeros(400)
    loss[60:101] = 5.0
    loss[195:201] = 5.0
    counts = {"first_episode": 60, "driven_before": 1, "driven_after_slowing": 0, "driven_after_handed_over": 0,
              "driven_after_driving": 1}
    split = estimate_split(*_study(loss, m, counts), **SETUP)
    assert list(split.columns) == list(SPLIT_COLUMNS) and len(split) == 1
    row = split.iloc[0]
    assert (row["runs"], row["open"], row["before"], row["after"]) == (1, 4, 1, 3)
    assert (row["estimate_prevents"], row["estimate_too_late"], row["estimate_no_episode"]) == (1, 1, 1)
    assert row["estimated_gain"] == pytest.approx(0.25) and row["driven_gain"] == pytest.approx(0.5)
    stale = _study(loss, m, counts)
    stale[3]["first_episode"] = None  # a run stored before the counts were kept: left out
    assert estimate_split(*stale, **SETUP).empty


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.booleans()), min_size=40, max_size=160))
def test_the_splits_estimated_gain_is_the_safety_cost_estimate(rows):
    alarm = np.array([a for a, _ in rows])
    m = np.array([b for _, b in rows], dtype=bool)
    loss = np.where(alarm, 5.0, 0.0)
    first = int(np.flatnonzero(alarm)[0]) if alarm.any() else len(alarm)
    counts = {"first_episode": first, "driven_before": 0, "driven_after_slowing": 0, "driven_after_handed_over": 0,
              "driven_after_driving": 0}
    scores, monitors, truth, driven, ids = _study(loss, m, counts)
    split = estimate_split(scores, monitors, truth, driven, ids, **SETUP)
    curve = estimate_curve(scores, monitors, truth, references=(), intensity_levels=(), **SETUP)
    estimated = curve.iloc[0]["prevented"]
    if math.isnan(estimated):
        assert split.iloc[0]["open"] == 0
    else:
        assert split.iloc[0]["estimated_gain"] == pytest.approx(estimated)


def test_rates_agree_within_the_factor_and_zero_only_with_zero():
    assert false_within(1.0, 1.5) and false_within(1.5, 1.0) and false_within(0.0, 0.0)
    assert not false_within(1.0, 1.6) and not false_within(0.0, 0.1) and not false_within(math.nan, 1.0)


def test_the_safety_cost_section_says_where_the_estimate_does_not_hold_and_why(tmp_path):
    curve = [{"monitor": "K", "kind": "k", "epsilon": 0.05, "prevented": 0.25, "handover_share": 0.2,
              "false_per_10min": 1.0, "median_lead_s": 3.0},
             {"monitor": "J", "kind": "j", "epsilon": 0.05, "prevented": 0.5, "handover_share": 0.2,
              "false_per_10min": 1.0, "median_lead_s": 3.0}]
    tables = [{"action": "handover", "monitor": m, "epsilon": 0.05, "rows": [{"model": "dave2"}],
               "total": {"prevented": p, "handover_share": 0.2, "false_per_10min": 1.2, "median_lead_s": 4.0}}
              for m, p in (("K", 0.5), ("J", 0.52))]
    split = [{"monitor": m, "kind": m.lower(), "epsilon": 0.05, "runs": 1, "open": 4, "before": 1, "driven_before": 1,
              "after": 3, "estimate_prevents": 1, "estimate_too_late": 1, "estimate_no_episode": 1,
              "driven_after": 1, "driven_after_slowing": 0, "driven_after_handed_over": 0, "driven_after_driving": 1,
              "estimated_gain": e, "driven_gain": d} for m, e, d in (("K", 0.25, 0.5), ("J", 0.5, 0.52))]
    text = "\n".join(safety_cost_markdown(curve, tables, tmp_path, 1.5, [], split))
    assert "| K | 0.05 | 1 | 4 | 1 (1) | 1 / 1 / 1 | 0 / 0 / 1 | 25% / 50% | 1.00 / 1.20 | no |" in text
    assert "| J | 0.05 | 1 | 4 | 1 (1) | 1 / 1 / 1 | 0 / 0 / 1 | 50% / 52% | 1.00 / 1.20 | yes |" in text
    why = next(line for line in text.splitlines() if line.startswith("Where the estimate does not hold"))
    assert "K at 0.05: of the 3 open-loop misbehaviours after the first episode" in why and "J at" not in why
    assert "estimate_split" not in "\n".join(safety_cost_markdown(curve, tables, tmp_path, 1.5))
