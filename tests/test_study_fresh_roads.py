"""Fresh roads in a study (`--test-tracks`): driven and scored like the training tracks, fitted on never, reported
apart, and kept when the folder is resumed."""

from __future__ import annotations

import pandas as pd
import pytest
from click.testing import CliRunner

import selforacle.study.grid as grid
from selforacle.cli import main
from selforacle.errors import DataError
from selforacle.evaluation.store import ResultsStore
from selforacle.sim.synthetic import road_frames, write_recording
from selforacle.study import StudyConfig, run_study
from selforacle.study.orchestrator import Study


def config(out, **overrides):
    base = {"models": ("dave2",), "tracks": ("lake",), "test_tracks": ("road:3",), "conditions": ("nominal", "fog"),
            "monitors": ("sae",), "laps": 1, "max_seconds": 8.0, "workers": 1, "monitor_epochs": {"sae": 1}}
    return StudyConfig(out=out, **{**base, **overrides})


@pytest.fixture(scope="module")
def fresh_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("fresh-study")
    write_recording(out / "data" / "collect-lake", road_frames(90, seed=3))  # stands for `sim collect` output
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(grid, "load_agent", lambda spec, **kw: "expert")
        report = run_study(config(out), log=lambda text: None)
    return out, report


def test_fresh_roads_are_scored_reported_apart_and_never_trained_on(fresh_study):
    out, report = fresh_study
    assert sorted(p.name for p in (out / "data").iterdir()) == ["collect-lake"]  # no training data of the road
    cells = {"/".join(r.split("/")[:3]) for r in pd.read_csv(out / "scores" / "sae.csv")["run"]}
    fresh_cells = {"/".join(r.split("/")[:3]) for r in pd.read_csv(out / "scores" / "fresh" / "sae.csv")["run"]}
    assert cells == {"dave2/lake/nominal", "dave2/lake/fog"}  # the training tracks' evaluation holds no fresh run
    assert fresh_cells == {"dave2/road:3/nominal", "dave2/road:3/fog"}
    with ResultsStore(out / "results.sqlite") as store:
        results = store.results()
        fresh_ids = set(store.settings().query("track == 'road:3'")["id"])
    assert results["fresh"]["tracks"] == ["road:3"]
    assert {r["scope"] for r in results["fresh"]["rows"]} >= {"total"}
    nominal = pd.read_csv(out / "report" / "fresh_nominal_runs.csv")
    assert list(nominal["track"].unique()) == ["road:3"] and nominal["frame_alarm_rate@0.05"].between(0, 1).all()
    main_table = pd.read_csv(out / "report" / "table1.csv")
    assert len(main_table) and len(fresh_ids) == 2
    text = report.read_text()
    assert "## Fresh roads" in text and "Fresh roads (never fitted on): road:3." in text
    assert text.index("## Table 1") < text.index("## Fresh roads")


def test_the_thresholds_do_not_depend_on_the_fresh_roads(fresh_study, tmp_path, monkeypatch):
    out, _ = fresh_study
    monkeypatch.setattr(grid, "load_agent", lambda spec, **kw: "expert")
    plain = tmp_path / "plain"
    write_recording(plain / "data" / "collect-lake", road_frames(90, seed=3))
    run_study(config(plain, test_tracks=()), log=lambda text: None)

    def thetas(folder):
        with ResultsStore(folder / "results.sqlite") as store:
            return {m["name"]: m["thetas"] for m in store.results()["monitors"]}

    assert thetas(plain) == thetas(out)
    assert not (plain / "report" / "fresh_table1.csv").exists()


def test_a_folder_keeps_its_fresh_roads(fresh_study):
    out, _ = fresh_study
    with pytest.raises(DataError, match="started with --test-tracks road:3"):
        Study(config(out, test_tracks=("road:4",)))
    with pytest.raises(DataError, match="started with --test-tracks road:3"):
        Study(config(out, test_tracks=()))
    result = CliRunner().invoke(main, ["study", "--out", str(out), "--tracks", "lake", "--test-tracks", "road:4",
                                       "--monitors", "sae"])
    assert result.exit_code == 2 and len(result.output.strip().splitlines()) == 1


def test_a_fresh_road_is_never_a_training_track(tmp_path):
    result = CliRunner().invoke(main, ["study", "--out", str(tmp_path / "s"), "--tracks", "lake,road:3",
                                       "--test-tracks", "road:2-3"])
    assert result.exit_code == 2 and "never trained on" in result.output


def test_the_learning_curve_is_a_table_and_a_plot(tmp_path):
    from selforacle.report.fresh import fresh_lines, nominal_budget_table

    curve = [{"training_tracks": n, "monitor": m, "auc_prc": p, "auc_prc_lo": p - 0.1, "auc_prc_hi": p + 0.1,
              "auc_prc_road_lo": p - 0.2, "auc_prc_road_hi": p + 0.2, "auc_roc": 0.8, "anomalous_windows": 9,
              "windows": 90, "roads": 6} for n, m, p in ((3, "FORECASTER@3", 0.3), (12, "FORECASTER", 0.4))]
    runs = [{"monitor": "SAE", "run": f"r{i}", "track": "road:1", "frame_alarm_rate@0.05": rate}
            for i, rate in enumerate((0.01, 0.04, 0.2))]
    text = "\n".join(fresh_lines({"tracks": ["road:1"], "rows": [{"scope": "total", "monitor": "SAE"}],
                                  "nominal_runs": runs, "learning_curve": curve}, tmp_path))
    assert "### Learning curve of the forecaster on the fresh roads" in text
    assert "| 12 | 0.400 | [0.30, 0.50] | [0.20, 0.60] |" in text
    assert (tmp_path / "learning_curve.png").is_file() and "![learning curve](learning_curve.png)" in text
    budget = nominal_budget_table(runs)
    assert budget.iloc[0][["runs", "within"]].tolist() == [3, 2] and budget.iloc[0]["highest"] == 0.2


def test_the_safety_cost_estimate_covers_the_fresh_roads_as_the_closed_loop_does(fresh_study):
    """The closed loop drives every run, fresh roads included, so the estimate beside it covers the same runs."""
    out, _ = fresh_study
    with ResultsStore(out / "results.sqlite", read_only=True) as store:
        results = store.results()
        settings = store.settings()
        nominal = settings[settings["condition"] == "nominal"]
        minutes = sum(len(store.frames(int(sid))) / float(info.get("fps", 12.0)) / 60.0
                      for sid, info in zip(nominal["id"], nominal["info"], strict=True))
    assert set(nominal["track"]) == {"lake", "road:3"}
    rows = [r for r in results["safety_cost"] if r["kind"] == "sae"]
    assert rows and all(r["nominal_minutes"] == pytest.approx(minutes) for r in rows)


def test_a_wrong_forecaster_data_folder_fails_before_any_simulation(fresh_study, tmp_path):
    out, _ = fresh_study
    empty = tmp_path / "empty"
    empty.mkdir()
    new = tmp_path / "new"
    result = CliRunner().invoke(main, ["study", "--out", str(new), "--tracks", "lake", "--monitors", "forecaster",
                                       "--forecaster-data", str(empty)])
    assert result.exit_code == 2 and "no study folder" in result.output
    assert not (new / "grid").exists()
    with pytest.raises(DataError, match="no training-track runs of epoch"):
        Study(config(tmp_path / "other", models=("epoch",), test_tracks=(), forecaster_data=(out,)))
    Study(config(tmp_path / "third", test_tracks=(), forecaster_data=(out,)))  # its lake runs of dave2: accepted
