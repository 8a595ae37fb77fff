"""The closed-loop target and the best driven point against it: most criteria met, then the smallest shortfall;
the reference oracles never chosen."""

from __future__ import annotations

import math

import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.evaluation.safety_cost import HANDOVER_TARGET, best_driven_point, criteria_met, shortfalls

COLUMNS = ["action", "monitor", "epsilon", "prevented", "handover_share", "false_per_10min"]


def table(*points):
    return pd.DataFrame([("handover", *p) for p in points], columns=COLUMNS)


REFS = [("FORESIGHT ORACLE", 0.05, 1.0, 0.22, 0.0), ("CONDITION ORACLE", 0.05, 1.0, 0.95, 0.0)]
MONITORS = [("LSTM", 0.05, 0.95, 0.55, 14.04), ("MC-Dropout", 0.05, 0.84, 0.37, 10.26),
            ("SAE", 0.05, 0.94, 0.68, 4.61)]


def test_the_target_is_ninety_percent_prevented_a_quarter_handed_over_one_false_handover_per_ten_minutes():
    assert (HANDOVER_TARGET.prevented, HANDOVER_TARGET.handover_share, HANDOVER_TARGET.false_per_10min) == \
        (0.9, 0.25, 1.0)
    with pytest.raises(AttributeError):
        HANDOVER_TARGET.prevented = 0.5  # type: ignore[misc]


def test_the_best_point_meets_the_most_criteria_then_misses_the_least():
    # LSTM and SAE both meet 'prevented' only; SAE misses by 1.72 + 3.61, LSTM by 1.2 + 13.04
    best = best_driven_point(table(*REFS, *MONITORS))
    assert best is not None and best["monitor"] == "SAE" and best["met"] == 1
    assert best["meets"] == {"prevented": True, "handover_share": False, "false_per_10min": False}
    assert best["shortfall"] == pytest.approx((0.68 - 0.25) / 0.25 + 3.61)
    assert shortfalls({"prevented": 0.45, "handover_share": 0.2, "false_per_10min": 1.0}) == \
        {"prevented": pytest.approx(0.5), "handover_share": 0.0, "false_per_10min": 0.0}


def test_a_point_that_meets_all_three_criteria_is_chosen():
    best = best_driven_point(table(*MONITORS, ("X", 0.01, 0.92, 0.2, 0.5)))
    assert best is not None and (best["monitor"], best["met"], best["shortfall"]) == ("X", 3, 0.0)
    assert all(criteria_met(best).values())


def test_the_references_are_never_chosen_and_an_empty_table_gives_none():
    assert best_driven_point(table(*REFS)) is None
    assert best_driven_point(table()) is None
    kinds = table(("Foresight", 0.05, 1.0, 0.1, 0.0), *MONITORS[:1]).assign(kind=["foresight", "lstm"])
    assert best_driven_point(kinds)["monitor"] == "LSTM"  # marked by kind as well as by name


def test_a_missing_figure_meets_nothing_and_ranks_behind_a_measured_one():
    assert criteria_met({"prevented": 0.95, "handover_share": 0.1}) == \
        {"prevented": True, "handover_share": True, "false_per_10min": False}
    best = best_driven_point(table(("A", 0.05, 0.95, 0.1, math.nan), ("B", 0.05, 0.95, 0.1, 9.0)))
    assert best["monitor"] == "B"


figures = st.one_of(st.floats(0, 1), st.just(math.nan))
points = st.tuples(st.sampled_from(["A", "B", "C", "FORESIGHT ORACLE", "CONDITION ORACLE"]), st.just(0.05), figures,
                   figures, st.one_of(st.floats(0, 30), st.just(math.nan)))


@settings(max_examples=200, deadline=None)
@given(st.lists(points, max_size=8))
def test_the_chosen_point_meets_at_least_as_many_criteria_as_every_other_monitor_point(rows):
    driven = table(*rows)
    best = best_driven_point(driven)
    candidates = [r for r in driven.to_dict("records") if not r["monitor"].endswith("ORACLE")]
    if not candidates:
        assert best is None
        return
    assert best is not None and not best["monitor"].endswith("ORACLE")
    assert best["met"] == sum(criteria_met(best).values())
    assert all(best["met"] >= sum(criteria_met(r).values()) for r in candidates)
