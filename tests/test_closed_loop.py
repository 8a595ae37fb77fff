"""The closed-loop study step end to end on a tiny study: a second invocation on a finished study folder."""

import json

import pandas as pd
import pytest

import selforacle.study.grid as grid
from selforacle.data.recordings import frame_rate, read_log
from selforacle.evaluation.closed_loop_results import DRIVEN_COUNTS, results, summarise
from selforacle.evaluation.estimate_split import driven_counts
from selforacle.evaluation.store import ResultsStore
from selforacle.sim.synthetic import road_frames, write_recording
from selforacle.study import StudyConfig, run_study
from selforacle.study.closed_loop import distance_m, pick_monitors, run_dir, step_key


def config(out, **overrides):
    base = {"models": ("dave2",), "tracks": ("lake",), "conditions": ("nominal", "fog"), "monitors": ("sae",),
            "laps": 1, "max_seconds": 4.0, "workers": 1, "monitor_epochs": {"sae": 1}, "healing": 12}
    return StudyConfig(out=out, **{**base, **overrides})


def test_closed_loop_on_a_finished_study_drives_each_run_again_reports_and_resumes(tmp_path, monkeypatch):
    monkeypatch.setattr(grid, "load_agent", lambda spec, **kw: "expert")  # no trained weights needed
    out = tmp_path / "study"
    write_recording(out / "data" / "collect-lake", road_frames(90, seed=3))
    run_study(config(out), log=lambda text: None)  # the open-loop study, finished
    assert "## Closed loop" not in (out / "report" / "report.md").read_text()

    cfg = config(out, closed_loop="slow", closed_loop_epsilons=(0.05, 0.01))
    report = run_study(cfg, log=lambda text: None)
    text = report.read_text()
    for heading in ("## Closed loop", "### SAE, epsilon 0.05, healing 'slow'", "### SAE, epsilon 0.01, healing 'slow'",
                    "| **total** |", "**Best closed loop.** SAE at epsilon", "closed loop"):
        assert heading in text
    assert (report.parent / "closed_loop.png").is_file()

    with ResultsStore(out / "results.sqlite") as store:
        df = results(store)
        keys = set(store.steps()["key"])
        assert store.step_info("closed-loop-monitors") == {"kinds": ["sae"]}  # the default, kept for resuming
    assert len(df) == 4 and set(df["condition"]) == {"nominal", "fog"} and set(df["epsilon"]) == {0.05, 0.01}
    for row in df.itertuples(index=False):
        rec = run_dir(out, "slow", "sae", row.epsilon, f"dave2-lake-{row.condition}")
        log = read_log(rec)
        assert len(log) == row.frames == 48  # 4 s at 12 fps
        assert int(log["healing"].sum()) == row.healing_frames  # the recording and the store agree
        assert row.distance_m == pytest.approx(distance_m(log, frame_rate(log)))
        open_info = json.loads((out / "grid" / "recordings" / f"dave2-lake-{row.condition}" / "run.json").read_text())
        assert row.open_misbehaviours == open_info["obes"] + open_info["crashes"]
        if row.healing_frames > 24:  # healed for most of the run: it drove less far than the open loop
            assert row.distance_m < row.open_distance_m
    assert "time/closed loop" in keys and step_key("slow", "sae", 0.05, "dave2-lake-fog") in keys

    # Resumable: a rerun drives nothing again, and the report is the same.
    def refuse(*args, **kwargs):
        raise AssertionError("drove a finished run again")

    monkeypatch.setattr(grid, "drive", refuse)
    assert run_study(cfg, log=lambda text: None) == report
    assert "### SAE, epsilon 0.05, healing 'slow'" in report.read_text()


def test_closed_loop_drives_only_the_runs_of_the_healing_models(tmp_path, monkeypatch):
    monkeypatch.setattr(grid, "load_agent", lambda spec, **kw: "expert")
    out = tmp_path / "study"
    write_recording(out / "data" / "collect-lake", road_frames(90, seed=3))
    cfg = config(out, models=("dave2", "epoch"), conditions=("nominal",), closed_loop="slow",
                 closed_loop_monitors=("sae",), closed_loop_models=("epoch",))
    run_study(cfg, log=lambda text: None)
    with ResultsStore(out / "results.sqlite") as store:
        df = results(store)
    assert list(df["model"]) == ["epoch"] and len(store_runs := list((out / "grid" / "recordings").iterdir())) == 2
    assert {p.name for p in store_runs} == {"dave2-lake-nominal", "epoch-lake-nominal"}  # the open loop drove both


def test_a_trend_variant_closes_the_loop_with_its_streaming_trend(tmp_path, monkeypatch):
    monkeypatch.setattr(grid, "load_agent", lambda spec, **kw: "expert")
    out = tmp_path / "study"
    write_recording(out / "data" / "collect-lake", road_frames(90, seed=3))
    cfg = config(out, conditions=("fog",), monitors=("sae", "sae-trend"), trend_horizon=6, closed_loop="slow",
                 closed_loop_monitors=("sae-trend",))
    run_study(cfg, log=lambda text: None)
    assert not (out / "monitors" / "sae-trend.pt").exists()  # built from the base's file in the worker
    with ResultsStore(out / "results.sqlite") as store:
        df = results(store)
    assert list(df["kind"]) == ["sae-trend"] and df["frames"].iloc[0] == 48
    log = read_log(run_dir(out, "slow", "sae-trend", 0.05, "dave2-lake-fog"))
    assert not log["healing"].iloc[:6].any()  # the trend is undefined for its first `horizon` frames: no alarm


def test_summary_counts_prevented_share_and_false_healing():
    rows = pd.DataFrame([
        {"condition": "fog", "open_misbehaviours": 4, "misbehaviours": 1, "healing_frames": 60, "frames": 600,
         "distance_m": 500.0, "minutes": 1.0, "open_distance_m": 800.0, "open_frames": 720, "fps": 12.0,
         "episodes": 3},
        {"condition": "nominal", "open_misbehaviours": 0, "misbehaviours": 0, "healing_frames": 30, "frames": 7200,
         "distance_m": 8000.0, "minutes": 10.0, "open_distance_m": 8000.0, "open_frames": 7200, "fps": 12.0,
         "episodes": 2},
    ])
    s = summarise(rows)
    assert s["prevented"] == pytest.approx(0.75)
    assert s["false_per_10min"] == pytest.approx(2.0)  # only the nominal run's episodes count
    assert s["healing_share"] == pytest.approx(90 / 7800)
    assert s["open_distance_per_min"] == pytest.approx(8800 / 11)


def test_default_monitors_are_the_best_two_by_auc_prc_plus_deeproad():
    aucs = {"sae": 0.2, "vae": 0.5, "lstm": None, "cae": 0.3, "deeproad": 0.1}
    assert pick_monitors(aucs) == ("vae", "cae", "deeproad")
    assert pick_monitors({"sae": None, "dae": float("nan")}) == ("sae", "dae")


@pytest.mark.parametrize(("args", "message"), [
    (["--healing-monitors", "sae"], "--healing-monitors needs --healing"),
    (["--healing", "handover", "--fallback", "no-such-driver"], "no-such-driver"),
    (["--healing", "slow", "--healing-epsilons", "0"], "not in (0, 1)"),
    (["--healing", "slow", "--healing-epsilons", "x"], "not a number"),
    (["--healing", "slow", "--healing-monitors", "sea"], "unknown monitor kind 'sea'"),
    (["--healing", "swerve"], "Invalid value for '--healing'"),
    (["--healing-models", "dave2"], "--healing-models needs --healing"),
    (["--healing", "slow", "--healing-models", "dave3"], "unknown driving model 'dave3'"),
])
def test_study_cli_checks_the_closed_loop_options(tmp_path, args, message):
    from click.testing import CliRunner

    from selforacle.cli import main

    out = tmp_path / "study"
    result = CliRunner().invoke(main, ["study", "--out", str(out), *args])
    assert result.exit_code == 2 and message in result.output
    assert not out.exists()


def test_handover_closed_loop_drives_monitors_and_references_resumes_and_reports(tmp_path, monkeypatch):
    monkeypatch.setattr(grid, "load_agent", lambda spec, **kw: "expert")
    out = tmp_path / "study"
    write_recording(out / "data" / "collect-lake", road_frames(90, seed=3))
    cfg = config(out, closed_loop="handover", closed_loop_monitors=("sae", "foresight", "condition"),
                 closed_loop_fallback="constant:0.0", closed_loop_takeover_s=0.5)
    report = run_study(cfg, log=lambda text: None)
    label = "handover-constant_0.0-0.5s"
    with ResultsStore(out / "results.sqlite") as store:
        df = results(store)
        stored = store.results()
    assert set(df["kind"]) == {"sae", "foresight", "condition"} and set(df["action"]) == {label}
    for row in df.itertuples(index=False):
        log = read_log(run_dir(out, label, row.kind, 0.05, f"dave2-lake-{row.condition}"))
        assert int(log["fallback"].sum()) == row.fallback_frames and row.wall_seconds > 0
        assert {c: getattr(row, c) for c in DRIVEN_COUNTS} == driven_counts(log)
        assert not (run_dir(out, label, row.kind, 0.05, f"dave2-lake-{row.condition}") / "IMG").exists() or not any(
            (run_dir(out, label, row.kind, 0.05, f"dave2-lake-{row.condition}") / "IMG").iterdir())
    cond = df[df["kind"] == "condition"].set_index("condition")
    assert cond.loc["nominal", "fallback_frames"] == 0 and cond.loc["fog", "fallback_frames"] > 0
    text = report.read_text()
    assert "## Safety-cost curve" in text and "CONDITION ORACLE" in text and "FORESIGHT ORACLE" in text
    assert "| " + label + " | SAE | 0.05 |" in text  # the time per setting, monitor and epsilon
    assert {r["kind"] for r in stored["safety_cost"]} == {"sae", "foresight", "condition", "intensity"}
    assert {r["kind"] for r in stored["estimate_split"]} == {"sae", "foresight", "condition"}
    assert "### Where the estimate parts from the driven loop, measured" in text
    assert (out / "report" / "estimate_split.csv").is_file()

    def refuse(*args, **kwargs):
        raise AssertionError("drove a finished run again")

    monkeypatch.setattr(grid, "drive", refuse)
    assert run_study(cfg, log=lambda text: None) == report
