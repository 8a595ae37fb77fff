"""Healing 'handover': the fallback driver, the reference oracles and the estimated safety-cost rule."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.alarms import episode_spans
from selforacle.bridge.protocol import FRAME_SHAPE, encode_telemetry
from selforacle.bridge.server import Bridge
from selforacle.control import Controller
from selforacle.data.recordings import read_log
from selforacle.evaluation.safety_cost import (
    RunTruth,
    beats_condition,
    beats_intensity,
    estimate_curve,
    estimate_on_driven_runs,
    foresight_alarms,
    intensity_alarms,
    reference_alarms,
    run_handover,
)
from selforacle.healing import TAKEOVER_S, Takeover, takeover_frames
from selforacle.labels import episodes
from selforacle.sim.agent_specs import make_agent
from selforacle.sim.runner import run_simulation
from selforacle.sim.tracks import get_track
from selforacle.study.healing_bound import ForesightOracle
from selforacle.study.online import reference_oracle

FRAME = np.full(FRAME_SHAPE, 90, dtype=np.uint8)


class Steady:
    def __init__(self, steering: float, throttle: float = 0.8) -> None:
        self.steering, self.throttle = steering, throttle

    def __call__(self, frame, telemetry):
        return self.steering, self.throttle


def drive_script(schedule, healing_frames, takeover, resets=()):
    """Controls of a Controller (model steers 0.1, fallback -0.7) over a fixed alarm schedule."""
    controller = Controller(Steady(0.1), ForesightOracle(np.asarray(schedule, dtype=bool), healing_frames),
                            healing="handover", fallback=Steady(-0.7), takeover_frames=takeover)
    out = []
    for i in range(len(schedule)):
        if i in resets:
            controller.reset()
        out.append(controller.step(FRAME, {"speed": 18.0}))
    return out


@settings(max_examples=150, deadline=None)
@given(st.lists(st.booleans(), max_size=80), st.integers(0, 6), st.integers(0, 8))
def test_the_fallback_drives_exactly_from_the_end_of_the_takeover_delay_to_the_end_of_the_episode(flags, h, t):
    controls = drive_script(flags, h, t)
    expected = np.zeros(len(flags), dtype=bool)
    for first, last in zip(*episode_spans(np.asarray(flags, dtype=bool), h), strict=True):
        expected[first + t:last + 1] = True
    assert [c.fallback for c in controls] == list(expected)
    for c, fb in zip(controls, expected, strict=True):
        assert c.steering == (-0.7 if fb else 0.1)
        if c.healing and not fb:  # taking over: the driving model steers under 'slow' (18 mph > 10: brake)
            assert c.throttle == 0.0 and c.brake > 0
        assert c.confidence == (-1 if c.healing else 1)


def test_a_restart_ends_the_handover():
    controls = drive_script([True] * 10, 5, 3, resets={5})
    assert [c.fallback for c in controls] == [False] * 3 + [True] * 2 + [False] * 3 + [True] * 2
    stream = Takeover(2)
    assert [stream.push(True) for _ in range(3)] == [False, False, True]
    stream.reset()
    assert stream.push(True) is False


def test_takeover_frames_and_the_default_time():
    assert TAKEOVER_S == 1.5 and takeover_frames(TAKEOVER_S, 12.0) == 18 and takeover_frames(0, 12.0) == 0
    with pytest.raises(ValueError):
        takeover_frames(-1.0, 12.0)
    with pytest.raises(ValueError, match="only with healing 'handover'"):
        Controller(Steady(0.0), ForesightOracle(np.zeros(3, bool), 2), healing="slow", fallback=Steady(0.0))


class ThenSwerve:
    """A scripted driver: the simulator's expert for `good` frames, then a hard right turn off the road."""

    def __init__(self, good: int) -> None:
        self.expert = make_agent("expert", get_track("lake"))
        self.good, self.frame = good, 0

    def __call__(self, frame, telemetry):
        self.frame += 1
        return self.expert(frame, telemetry) if self.frame <= self.good else (0.6, 0.8)


def test_the_foresight_oracle_with_handover_prevents_a_scripted_misbehaviour_that_none_does_not(tmp_path):
    kwargs = {"max_seconds": 20.0, "progress": False, "seed": 1}
    run_simulation("lake", "nominal", 1, ThenSwerve(150), tmp_path / "open", **kwargs)
    m = read_log(tmp_path / "open")["misbehaviour"].to_numpy() > 0
    first = int(episodes(m)[0][0])
    assert first > 150  # the swerve leaves the road some frames after it starts
    schedule = foresight_alarms(m, 30, 50)

    def misbehaviour_until(name: str, healing: str, **extra) -> int:
        run_simulation("lake", "nominal", 1, ThenSwerve(150), tmp_path / name, healing=healing,
                       oracle=ForesightOracle(schedule, 60), **kwargs, **extra)
        log = read_log(tmp_path / name)
        return int((log["misbehaviour"].to_numpy()[:first + 10] > 0).sum())

    assert misbehaviour_until("none", "none") > 0
    assert misbehaviour_until("handover", "handover", fallback="expert") == 0


def test_the_condition_oracle_hands_over_on_the_first_non_nominal_frame(tmp_path):
    kwargs = {"max_seconds": 3.0, "progress": False}
    run_simulation("lake", "fog", 1, "expert", tmp_path / "open", **kwargs)
    open_log = read_log(tmp_path / "open")
    oracle = reference_oracle("condition", open_log, window=30, reaction=50, healing_frames=60)
    summary = run_simulation("lake", "fog", 1, "expert", tmp_path / "healed", healing="handover", oracle=oracle,
                             fallback="constant:0.0", takeover_s=0.0, images=False, **kwargs)
    log = read_log(tmp_path / "healed")
    non_nominal = np.flatnonzero(log["intensity"].to_numpy() > 0)
    assert len(non_nominal) and non_nominal[0] > 0  # the fog starts from nothing at t = 0
    assert int(np.flatnonzero(log["fallback"].to_numpy() > 0)[0]) == int(non_nominal[0])
    assert summary.extra["fallback_frames"] == int(log["fallback"].sum())
    assert not (tmp_path / "healed" / "IMG").exists() or not any((tmp_path / "healed" / "IMG").iterdir())


def test_the_estimate_counts_prevention_by_the_rule():
    alarm = np.zeros(40, dtype=bool)
    alarm[10] = True  # one episode [10, 15] with h = 5
    for start, prevented in ((13, 1), (12, 0), (15, 1), (16, 0), (9, 0)):
        m = np.zeros(40, dtype=bool)
        m[start:start + 2] = True
        got = run_handover(alarm, m, healing_frames=5, takeover=3)
        assert got.prevented == prevented, start
        assert got.leads == ((start - 10,) if prevented else ())
        assert got.fallback_frames == 3 and got.episodes == 1  # frames 13, 14, 15


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.booleans()), max_size=80), st.integers(0, 6), st.integers(0, 8))
def test_the_estimate_prevents_exactly_the_misbehaviours_whose_first_frame_the_fallback_drives(rows, h, t):
    alarm = np.array([a for a, _ in rows], dtype=bool)
    m = np.array([b for _, b in rows], dtype=bool)
    fallback = np.array([c.fallback for c in drive_script(alarm, h, t)], dtype=bool)
    got = run_handover(alarm, m, healing_frames=h, takeover=t)
    starts = episodes(m)[0]
    assert got.prevented == int(fallback[starts].sum()) and got.misbehaviours == len(starts)
    assert got.fallback_frames == int(fallback.sum())


def test_estimate_curve_rows_and_the_condition_oracle_comparison():
    import pandas as pd

    n = 120
    m = np.zeros(n, dtype=bool)
    m[100:104] = True
    intensity = np.linspace(0, 1, n)
    truth = {1: RunTruth("fog", 12.0, m, intensity), 2: RunTruth("nominal", 12.0, np.zeros(n, bool), np.zeros(n))}
    loss = np.zeros(n)
    loss[80] = 5.0  # alarms at frame 80 only: episode [80, 140) covers 100 with 20 frames' lead
    scores = {"k": pd.DataFrame({"setting_id": [1] * n + [2] * n, "frame": list(range(n)) * 2,
                                 "loss": np.concatenate([loss, np.zeros(n)])})}
    curve = estimate_curve(scores, {"k": ("K", 1, {0.05: 1.0})}, truth, healing_frames=60, window=30,
                           reaction=50, takeover_s=1.5)
    k = curve[curve["kind"] == "k"].iloc[0]
    assert k["prevented"] == 1.0 and k["median_lead_s"] == pytest.approx(20 / 12)
    assert k["handover_share"] == pytest.approx((120 - 98) / 120)  # frames 98..119 of the fog run
    assert k["false_per_10min"] == 0.0
    cond = curve[curve["kind"] == "condition"].iloc[0]
    assert cond["prevented"] == 1.0 and cond["handover_share"] == pytest.approx((119 - 18) / 120)
    foresight = curve[curve["kind"] == "foresight"].iloc[0]
    assert foresight["prevented"] == 1.0
    winners = beats_condition(curve)
    assert [w["monitor"] for w in winners] == ["K"] and winners[0]["saved_pp"] == pytest.approx(
        100 * ((101 - 22) / 120))


def test_the_bridge_sends_the_human_takes_over_and_drives_with_the_fallback():
    schedule = np.array([False, True, True, True, False], dtype=bool)
    bridge = Bridge(Steady(0.3, 0.9), ForesightOracle(schedule, 0), healing="handover", fallback=Steady(-0.4, 0.5),
                    takeover_frames=1)
    packet = encode_telemetry(FRAME, 0.0, 0.5, 8.0)
    replies = [bridge.on_telemetry(packet)[1] for _ in schedule]
    assert [r["confidence"] for r in replies] == ["1", "-1", "-1", "-1", "1"]
    assert [float(r["steering_angle"]) for r in replies] == [0.3, 0.3, -0.4, -0.4, 0.3]
    without = Bridge(Steady(0.3, 0.9), ForesightOracle(schedule, 0), healing="handover", takeover_frames=1)
    replies = [without.on_telemetry(packet)[1] for _ in schedule]  # the person at the simulator takes over
    assert [r["confidence"] for r in replies] == ["1", "-1", "-1", "-1", "1"]
    assert [float(r["steering_angle"]) for r in replies] == [0.3] * 5


def test_drive_and_sim_run_check_the_handover_options(tmp_path):
    from click.testing import CliRunner

    from selforacle.cli import main

    result = CliRunner().invoke(main, ["drive", "--agent", "dave2", "--fallback", "epoch"])
    assert result.exit_code == 2 and "--fallback needs --healing handover" in result.output
    result = CliRunner().invoke(main, ["sim", "run", "--track", "lake", "--agent", "expert", "--out",
                                       str(tmp_path / "r"), "--healing", "handover"])
    assert result.exit_code == 2 and "--healing needs --monitor" in result.output


def test_a_white_box_kind_runs_online_for_its_driving_model_on_the_frames_scored_offline():
    from selforacle.monitors import make
    from selforacle.oracle import OnlineOracle
    from selforacle.sim.synthetic import road_frames
    from selforacle.study.online import monitor_for_run
    from selforacle.study.whitebox import ByDrivingModel

    raw = road_frames(30, seed=3)
    member = make("mcdropout", driving_model="chauffeur", passes=2, score_stride=4, scope="last",
                  calibration_split=0.5)
    prepared = np.stack([member.preprocess(f) for f in raw])
    member.fit(np.concatenate([prepared, prepared]))
    offline = np.flatnonzero(np.isfinite(member.score(prepared)))
    kind = ByDrivingModel("mcdropout", {"chauffeur": member})
    online = monitor_for_run(kind, "chauffeur")
    assert member.online_stride == 4 and online.threshold(0.05) == kind.threshold(0.05)
    stream = online.stream()
    values = [stream.push(f) for f in raw]
    assert [i for i, v in enumerate(values) if v is not None] == list(offline) == [12, 16, 20, 24, 28]
    a, b = kind.scale_["chauffeur"]
    assert all(v is None or np.isfinite(v) for v in values) and b > 0 and np.isfinite(a)
    steps = [OnlineOracle(online, 0.05).step(f) for f in raw[:2]]
    assert all(s.score is None for s in steps)  # nothing scored before the context and the stride


def test_the_safety_cost_section_says_which_models_were_driven():
    from selforacle.report.closed_loop import driven_scope

    assert driven_scope([]) == ""
    tables = [{"action": "handover", "monitor": "LSTM", "epsilon": 0.05,
               "rows": [{"model": "dave2"}, {"model": "epoch"}]},
              {"action": "handover", "monitor": "SAE", "epsilon": 0.05, "rows": [{"model": "dave2"}]},
              {"action": "slow", "monitor": "SAE", "epsilon": 0.05, "rows": [{"model": "chauffeur"}]}]
    sentence = driven_scope(tables)
    assert "runs of dave2, epoch" in sentence and "fewer models for SAE (dave2)" in sentence
    assert "chauffeur" not in sentence and "LSTM" not in sentence


def test_a_point_driven_on_some_models_is_estimated_over_those_models_runs_only():
    import pandas as pd

    n = 120
    m = np.zeros(n, dtype=bool)
    m[100:104] = True
    truth = {1: RunTruth("fog", 12.0, m, np.linspace(0, 1, n)), 2: RunTruth("fog", 12.0, m, np.linspace(0, 1, n))}
    caught, missed = np.zeros(n), np.zeros(n)
    caught[80] = 5.0  # run 1 (dave2): its failure prevented; run 2 (epoch): no alarm
    scores = {"k": pd.DataFrame({"setting_id": [1] * n + [2] * n, "frame": list(range(n)) * 2,
                                 "loss": np.concatenate([caught, missed])})}
    setup = {"healing_frames": 60, "window": 30, "reaction": 50, "takeover_s": 1.5}
    monitors = {"k": ("K", 1, {0.05: 1.0, 0.1: 0.5})}
    assert estimate_curve(scores, monitors, truth, **setup).iloc[0]["prevented"] == 0.5
    driven = pd.DataFrame({"action": ["handover", "handover", "handover", "slow"], "kind": ["k", "k", "k", "k"],
                           "epsilon": [0.05, 0.1, 0.1, 0.05], "model": ["dave2", "dave2", "epoch", "epoch"]})
    same = estimate_on_driven_runs(scores, monitors, truth, {1: "dave2", 2: "epoch"}, driven, **setup)
    assert len(same) == 1  # epsilon 0.1 covers both models; 'slow' is no handover point
    row = same.iloc[0]
    assert (row["monitor"], row["epsilon"], row["models"], row["prevented"]) == ("K", 0.05, "dave2", 1.0)

def test_the_safety_cost_section_puts_the_like_for_like_estimate_beside_a_partly_driven_point(tmp_path):
    from selforacle.report.closed_loop import safety_cost_markdown

    curve = [{"monitor": "K", "kind": "k", "epsilon": 0.05, "prevented": 0.5, "handover_share": 0.2,
              "false_per_10min": 1.0, "median_lead_s": 3.0}]
    tables = [{"action": "handover", "monitor": "K", "epsilon": 0.05, "rows": [{"model": "dave2"}],
               "total": {"prevented": 0.9, "handover_share": 0.3, "false_per_10min": 2.0, "median_lead_s": 4.0}}]
    same = [{**curve[0], "prevented": 0.8, "models": "dave2"}]
    text = "\n".join(safety_cost_markdown(curve, tables, tmp_path, 1.5, same))
    assert "| K | 0.05 | dave2 | 80% | 90% | 20% | 30% | 1.00 | 2.00 |" in text
    assert "fewer models" not in text  # the only driven point defines the driven scope
    assert "| K | 0.05 | 50% | 90% |" in text


def test_the_safety_cost_section_names_safety_gain_residual_hazard_and_availability_cost_and_ends_on_the_target(
        tmp_path):
    from selforacle.report.closed_loop import safety_cost_markdown

    curve = [{"monitor": m, "kind": k, "epsilon": e, "prevented": p, "handover_share": h, "false_per_10min": f,
              "median_lead_s": 3.0} for m, k, e, p, h, f in [("K", "k", 0.05, 0.5, 0.2, 1.0),
                                                             ("FORESIGHT ORACLE", "foresight", math.nan, 1.0, 0.1, 0.0)]]
    tables = [{"action": "handover", "monitor": m, "epsilon": 0.05, "rows": [{"model": "dave2"}],
               "total": {"prevented": p, "handover_share": h, "false_per_10min": f, "median_lead_s": 4.0}}
              for m, p, h, f in [("K", 0.92, 0.3, 0.5), ("FORESIGHT ORACLE", 1.0, 0.2, 0.0)]]
    lines = safety_cost_markdown(curve, tables, tmp_path, 1.5)
    text = "\n".join(lines)
    assert "Guerin et al. (2023)" in text and "*residual hazard*: the share left, 1 - safety gain" in text
    assert ("| monitor | epsilon | safety gain (prevented) est. | driven | residual hazard driven | availability cost "
            "(handed over) est. | driven |") in text
    assert "| K | 0.05 | 50% | 92% | 8% | 20% | 30% | 1.00 | 0.50 |" in text
    assert lines[-1] == ("Best driven point against the target (>= 90% prevented, <= 25% handed over, <= 1 false "
                         "handover per 10 min): K at epsilon 0.05: 92% prevented, 30% handed over, 0.50 per 10 min; "
                         "meets 2 of 3.")
    tables[0]["total"]["handover_share"] = 0.25
    assert safety_cost_markdown(curve, tables, tmp_path, 1.5)[-1].endswith("; meets the target.")
    assert "Best driven point" not in "\n".join(safety_cost_markdown(curve, tables[1:], tmp_path, 1.5))


def _one_failure_curve(levels):
    import pandas as pd

    n = 120
    m = np.zeros(n, dtype=bool)
    m[100:104] = True
    truth = {1: RunTruth("fog", 12.0, m, np.linspace(0, 1, n)), 2: RunTruth("nominal", 12.0, np.zeros(n, bool),
                                                                             np.zeros(n))}
    loss = np.zeros(n)
    loss[80] = 5.0  # K: one episode from frame 80, 20 frames before the failure
    scores = {"k": pd.DataFrame({"setting_id": [1] * n + [2] * n, "frame": list(range(n)) * 2,
                                 "loss": np.concatenate([loss, np.zeros(n)])})}
    return estimate_curve(scores, {"k": ("K", 1, {0.05: 1.0})}, truth, healing_frames=60, window=30, reaction=50,
                          takeover_s=1.5, intensity_levels=levels)


def test_the_intensity_oracle_hands_over_while_the_intensity_exceeds_its_level():
    curve = _one_failure_curve((0.6, 0.7))
    graded = curve[curve["kind"] == "intensity"].set_index("level")
    # intensity i/119 exceeds 0.6 from frame 72 (lead 28 >= the 18 takeover frames), 0.7 from frame 84 (lead 16)
    assert graded.loc[0.6, "prevented"] == 1.0 and graded.loc[0.7, "prevented"] == 0.0
    assert graded.loc[0.6, "handover_share"] == pytest.approx((119 - 90 + 1) / 120)
    assert graded.loc[0.6, "median_lead_s"] == pytest.approx(28 / 12)
    assert curve[curve["kind"] != "intensity"]["level"].isna().all()
    assert not (_one_failure_curve(())["kind"] == "intensity").any()


def test_the_monitor_that_hands_over_less_than_the_cheapest_oracle_point_preventing_as_much_is_named():
    curve = _one_failure_curve((0.6, 0.7))
    winners = beats_intensity(curve)
    assert len(winners) == 1
    w = winners[0]
    # K: 100% with 22/120; at 100% the oracle's line hands over 30/120 (intensity > 0.6)
    assert w["monitor"] == "K" and w["oracle_handover_share"] == pytest.approx(30 / 120)
    assert w["saved_pp"] == pytest.approx(100 * 8 / 120)
    # between the oracle's points its handover share is interpolated: level 0.7 prevents 0% with 18/120
    half = curve.copy()
    half.loc[half["kind"] == "k", ["prevented", "handover_share"]] = [0.5, 0.15]
    (w,) = beats_intensity(half)
    assert w["oracle_handover_share"] == pytest.approx((18 + 30) / 2 / 120)
    assert w["saved_pp"] == pytest.approx(100 * (24 / 120 - 0.15))
    below = curve[curve["kind"] != "intensity"].copy()
    below.loc[below["kind"] == "k", "prevented"] = 0.5  # outside the range of the oracle's points (100% only)
    assert beats_intensity(below) == []
    worse = curve.copy()
    worse.loc[worse["kind"] == "k", "handover_share"] = 0.5
    assert beats_intensity(worse) == []


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(0, 1), min_size=1, max_size=60), st.lists(st.booleans(), min_size=1, max_size=60),
       st.integers(0, 6), st.integers(0, 8))
def test_a_higher_intensity_level_never_hands_over_more_nor_prevents_more(values, mis, h, t):
    n = min(len(values), len(mis))
    intensity, m = np.asarray(values[:n]), np.asarray(mis[:n], dtype=bool)
    assert np.array_equal(intensity_alarms(intensity, 0.0),
                          reference_alarms("condition", m, intensity, window=3, reaction=2))
    before = None
    for level in (0.0, 0.25, 0.5, 0.75):
        got = run_handover(intensity_alarms(intensity, level), m, healing_frames=h, takeover=t)
        if before is not None:
            assert got.fallback_frames <= before.fallback_frames and got.prevented <= before.prevented
        before = got


def test_the_safety_cost_section_shows_the_intensity_levels_and_renders_results_stored_without_them(tmp_path):
    from selforacle.report.closed_loop import safety_cost_markdown

    curve = _one_failure_curve((0.6, 0.7)).to_dict("records")
    text = "\n".join(safety_cost_markdown(curve, [], tmp_path, 1.5))
    assert "| INTENSITY ORACLE | intensity > 0.6 | 100% |" in text
    assert "K at epsilon 0.05 (100% with 18% against the oracle's 25%, 6.7 points less)" in text
    old = [{k: v for k, v in r.items() if k != "level"} for r in curve if r["kind"] != "intensity"]
    text = "\n".join(safety_cost_markdown(old, [], tmp_path, 1.5))
    assert "intensity >" not in text and "| CONDITION ORACLE | reference |" in text


def test_the_safety_cost_plot_draws_the_driven_monitors_then_the_widest_margins_at_most_five(tmp_path):
    """Eight monitors: the driven one first, then the four with the largest prevented-minus-handed-over margin;
    each line and reference in its own colour, none in the intensity oracle's grey."""
    import pandas as pd

    from selforacle.report.plots import (
        SAFETY_COST_MONITORS,
        SAFETY_COST_PALETTE,
        safety_cost_monitors,
        safety_cost_plot,
    )

    rows = [{"monitor": f"M{i}", "epsilon": e, "level": math.nan, "prevented": p, "handover_share": 0.5}
            for i, p in enumerate((0.9, 0.8, 0.7, 0.6, 0.55, 0.52, 0.51, 0.1)) for e in (0.05, 0.01)]
    rows.append({"monitor": "FORESIGHT ORACLE", "epsilon": math.nan, "level": math.nan, "prevented": 1.0,
                 "handover_share": 0.2})
    est = pd.DataFrame(rows)
    driven = pd.DataFrame([{"monitor": "M7", "epsilon": 0.05, "prevented": 0.3, "handover_share": 0.1}])
    assert safety_cost_monitors(est, driven) == ["M7", "M0", "M1", "M2", "M3"]
    assert len(safety_cost_monitors(est, driven.iloc[:0])) == SAFETY_COST_MONITORS
    assert "tab:gray" not in SAFETY_COST_PALETTE and len(set(SAFETY_COST_PALETTE)) == len(SAFETY_COST_PALETTE)
    assert safety_cost_plot(est, driven, tmp_path / "sc.png") == "sc.png" and (tmp_path / "sc.png").stat().st_size
