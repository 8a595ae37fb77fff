"""The report's opening summary, from stored results: scope, best monitor per protocol with chance, best per
condition group by group, the closed-loop headline and where the time went, in at most ten lines."""

from __future__ import annotations

import pandas as pd
from hypothesis import given
from hypothesis import strategies as st

from selforacle.report.markdown import header_lines
from selforacle.report.summary import (
    MAX_LINES,
    OTHER,
    chance,
    condition_groups,
    condition_lines,
    protocol_lines,
    summary_lines,
    time_line,
)
from selforacle.report.tables import study_step_seconds


def row(monitor, prc, scope="total", tp=10, fn=10, fp=30, tn=150):
    return {"scope": scope, "monitor": monitor, "strict/auc_prc": prc, "strict/auc_prc_lo": prc - 0.05,
            "strict/auc_prc_hi": prc + 0.05, "strict/auc_roc": 0.8, "strict/tp@0.05": tp, "strict/fn@0.05": fn,
            "strict/fp@0.05": fp, "strict/tn@0.05": tn}


def test_best_monitor_per_protocol_over_the_total_rows_with_its_interval_and_chance():
    rows = [row("SAE", 0.20), row("LSTM", 0.35), row("VAE", float("nan")), row("VAE", 0.99, scope="dave2")]
    (line,) = protocol_lines(rows, ["strict", "paper"])  # no paper cells: no paper line
    assert "LSTM, AUC-PRC 0.350 [0.30, 0.40]" in line and "chance AUC-PRC 0.100" in line  # 20 of 200 windows
    assert "VAE" not in line
    assert chance(row("X", 0.1), "strict") == 0.1 and chance({"strict/tp@0.05": None}, "strict") is None


def test_best_per_condition_one_line_per_group_unknown_conditions_last():
    per = [{"condition": c, "monitor": m, "auc_prc": v, "chance_auc_prc": 0.05}
           for c, m, v in [("fog", "SAE", 0.3), ("fog", "LSTM", 0.4), ("speed", "SAE", 0.6), ("speed", "LSTM", 0.2),
                           ("rain", "SAE", float("nan"))]]
    lines = condition_lines(per)
    assert len(lines) == 2
    assert "weather and light" in lines[0] and "fog LSTM 0.400 (chance 0.050)" in lines[0] and "rain" not in lines[0]
    assert OTHER in lines[1] and "speed SAE 0.600" in lines[1]


@given(st.lists(st.sampled_from(["nominal", "fog", "rain", "daynight+snow", "speed", "delay", "x"]), unique=True))
def test_condition_groups_keep_every_unexpected_condition_once(conditions):
    groups = condition_groups(conditions)
    flat = [c for members in groups.values() for c in members]
    assert sorted(flat) == sorted(c for c in conditions if c != "nominal")
    assert list(groups)[-1:] in ([], [OTHER], ["weather and light"])


def test_time_line_gives_the_total_and_each_steps_share_largest_first():
    steps = pd.DataFrame({"key": ["time/simulations", "time/training", "cost/train/SAE", "time/idle"],
                          "info": [{"seconds": 5400.0}, {"seconds": 1800.0}, {"seconds": 999.0}, {"seconds": 0.0}]})
    assert time_line(steps) == "**Time.** 2.0 h of wall time: simulations 75%, training 25%."
    assert time_line(pd.DataFrame({"key": [], "info": []})) is None


def test_a_part_timed_inside_a_step_is_not_summed_beside_it():
    steps = pd.DataFrame({"key": ["time/collect", "time/forecaster", "time/scoring"],
                          "info": [{"seconds": 1200.0}, {"seconds": 2000.0}, {"seconds": 2400.0}]})
    assert study_step_seconds(steps) == ({"collect": 1200.0, "scoring": 2400.0},
                                         {"scoring": {"forecaster": 2000.0}})
    assert time_line(steps) == "**Time.** 60 min of wall time: scoring 67%, collect 33%."
    stored = {"fps": 12.0, "labelling": {"window": 30, "reaction": 50, "healing": 60}}
    (line,) = [li for li in header_lines(stored, steps, [], {}) if li.startswith("Wall time per step")]
    assert line.endswith("collect 1200 s, scoring 2400 s (of which forecaster 2000 s); total 3600 s.")


def test_summary_has_at_most_ten_lines_and_leads_with_the_scope():
    grid = [{"condition": c, "misbehaviours": 2, "obes": 1, "crashes": 1, "frames": 100} for c in ("nominal", "fog")]
    per = [{"condition": f"c{i}", "monitor": "SAE", "auc_prc": 0.5, "chance_auc_prc": 0.1} for i in range(3)]
    results = {"grid": grid, "monitors": [{}], "rows": [row("SAE", 0.3)], "per_condition": per,
               "closed_loop": [{"monitor": "SAE", "epsilon": 0.05, "action": "slow",
                                "total": {"prevented": 0.5, "false_per_10min": 1.25, "open_misbehaviours": 4.0,
                                          "misbehaviours": 2.0}}]}
    steps = pd.DataFrame({"key": ["time/simulations"], "info": [{"seconds": 60.0}]})
    lines = summary_lines(results, steps, ["strict", "paper", "nominal"])
    assert 0 < len(lines) <= MAX_LINES and all(line.startswith("- **") for line in lines)
    assert lines[0] == ("- **Scope.** 2 runs (1 under unexpected conditions, 1 nominal), 4 misbehaviours (2 OBEs, "
                        "2 crashes), 200 frames; 1 monitors.")
    closed = next(line for line in lines if "Closed loop" in line)
    assert "SAE at epsilon 0.05 with healing 'slow' prevented 50%" in closed and "1.25 false healing" in closed
    assert lines[-1] == "- **Time.** 60 s of wall time: simulations 100%."


def test_summary_gives_the_best_driven_handover_point_against_the_target_within_ten_lines():
    grid = [{"condition": "fog", "misbehaviours": 2, "obes": 1, "crashes": 1, "frames": 100}]
    per = [{"condition": c, "monitor": "SAE", "auc_prc": 0.5, "chance_auc_prc": 0.1} for c in ("fog", "speed")]
    strict = row("SAE", 0.3)
    full = {**strict, **{k.replace("strict/", f"{p}/"): v for k, v in strict.items() if k.startswith("strict/")
                         for p in ("paper", "nominal")}}  # a line per protocol
    handover = [{"monitor": m, "epsilon": 0.05, "action": "handover",
                 "total": {"prevented": p, "handover_share": h, "false_per_10min": f, "open_misbehaviours": 10.0,
                           "misbehaviours": 10.0 * (1 - p)}}
                for m, p, h, f in [("FORESIGHT ORACLE", 1.0, 0.2, 0.0), ("LSTM", 0.95, 0.55, 14.04),
                                   ("SAE", 0.94, 0.68, 4.61)]]
    results = {"grid": grid, "monitors": [{}], "rows": [full], "per_condition": per, "closed_loop": handover}
    steps = pd.DataFrame({"key": ["time/simulations"], "info": [{"seconds": 60.0}]})
    lines = summary_lines(results, steps, ["strict", "paper", "nominal"])
    assert len(lines) == 9 <= MAX_LINES and lines[-1].startswith("- **Time.**")  # every kind of line, and time
    (target,) = [line for line in lines if "target" in line]
    assert target == ("- **Closed-loop target.** Best driven point against the target (>= 90% prevented, <= 25% "
                      "handed over, <= 1 false handover per 10 min): SAE at epsilon 0.05: 94% prevented, 68% handed "
                      "over, 4.61 per 10 min; meets 1 of 3.")
    slow = [{**t, "action": "slow"} for t in handover]
    assert not any("target" in line for line in summary_lines({**results, "closed_loop": slow}, steps, ["strict"]))


def test_monitor_info_stores_the_registry_white_box_flag():
    from selforacle.evaluation.study_results import MonitorInfo, monitor_info

    class Fitted:
        filter_k_, gamma_ = 3, None

        def __init__(self, kind):
            self.kind = kind

        def threshold(self, epsilon):
            return 1.0

    infos = [monitor_info(k, Fitted(k), epsilons=(0.05,)) for k in ("mcdropout", "sae-gradient")]
    assert [i.white_box for i in infos] == [True, False]
    assert MonitorInfo.from_dict(infos[0].to_dict()).white_box  # kept through the stored results
