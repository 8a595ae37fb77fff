"""The study end to end on a tiny configuration: synthetic nominal data, the expert as driver, short runs."""

import json
import sqlite3
import sys

import pandas as pd
import pytest

import selforacle.study.grid as grid
from selforacle.errors import UnknownIdError
from selforacle.sim.synthetic import road_frames, write_recording
from selforacle.study import StudyConfig, parse_list, run_study


@pytest.fixture(scope="module")
def study_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    write_recording(out / "data" / "collect-lake", road_frames(90, seed=3))  # stands for `sim collect` output
    return out


def config(out, **overrides):
    base = {"models": ("dave2",), "tracks": ("lake",), "conditions": ("nominal", "fog"), "monitors": ("sae", "deeproad"),
            "laps": 1, "max_seconds": 10.0, "workers": 1, "monitor_epochs": {"sae": 1}}
    return StudyConfig(out=out, **{**base, **overrides})


def test_study_runs_reports_and_resumes(study_out, monkeypatch):
    monkeypatch.setattr(grid, "load_agent", lambda spec, **kw: "expert")  # no trained weights needed
    notices = []
    report = run_study(config(study_out), log=notices.append)
    assert any("DeepRoad skipped" in n for n in notices)  # no weights, no stand-in: a notice, not a failure
    text = report.read_text()
    for heading in ("## Table 1", "## RQ2", "nominal FPR", "## Agreement with the paper", "Wall time per step",
                    "## Cost per monitor"):
        assert heading in text
    assert (report.parent / "timeline-dave2-lake-fog.png").is_file()
    assert (study_out / "datasheet.md").read_text().count("| dave2 | lake |") == 2
    scores = pd.read_csv(study_out / "scores" / "sae.csv")
    assert set(scores.columns) == {"run", "frame", "misbehaviour", "loss"}
    assert scores["run"].nunique() == 2 and scores["loss"].notna().all()
    with sqlite3.connect(study_out / "results.sqlite") as db:
        steps = {k for (k,) in db.execute("SELECT key FROM steps")}
        assert {"monitor/sae", "frames/dave2-lake-fog", "score/SAE/dave2-lake-nominal", "cost/train/SAE",
                "cost/score/SAE", "cost/decode/SAE"} <= steps
        assert db.execute("SELECT COUNT(*) FROM prec_recall WHERE monitor='SAE'").fetchone()[0] > 0

    # A rerun recomputes nothing that is stored: training, driving and scoring would fail if called.
    def refuse(*args, **kwargs):
        raise AssertionError("recomputed a finished step")

    monkeypatch.setattr("selforacle.monitors.reconstructor.ReconstructorMonitor._fit", refuse)
    monkeypatch.setattr(grid, "drive", refuse)
    monkeypatch.setattr("selforacle.study.jobs.load_frames_shared", refuse)
    assert run_study(config(study_out), log=notices.append) == report
    info = json.loads((study_out / "grid" / "recordings" / "dave2-lake-fog" / "run.json").read_text())
    assert info["frames"] == 120  # 10 s at 12 fps


def test_deeproad_stand_in_runs_in_the_study_labelled(study_out, monkeypatch):
    """With a stand-in, DeepRoad is trained, scores every run (strided) and is never reported as DeepRoad."""
    monkeypatch.setattr(grid, "load_agent", lambda spec, **kw: "expert")
    cfg = config(study_out, deeproad_standin="random-vgg19", quick=True)
    report = run_study(cfg, log=lambda text: None).read_text()
    label = "DeepRoad stand-in (random VGG19, not ImageNet VGG19)"
    assert f"| {label} |" in report and "This row used a stand-in" in report
    assert "| DeepRoad |" not in report
    scores = pd.read_csv(study_out / "scores" / "deeproad.csv")
    assert scores["loss"].notna().any() and scores["loss"].isna().any()  # strided: some frames unscored


def test_parse_list():
    assert parse_list("sae, vae", ("sae", "vae"), "monitor kind") == ("sae", "vae")
    with pytest.raises(UnknownIdError, match="did you mean"):
        parse_list("sea", ("sae",), "monitor kind")


def test_study_cli_refuses_unknown_names(tmp_path):
    from click.testing import CliRunner

    from selforacle.cli import main

    result = CliRunner().invoke(main, ["study", "--out", str(tmp_path), "--monitors", "sae,nope"])
    assert result.exit_code == 2 and "unknown monitor kind 'nope'" in result.output
    result = CliRunner().invoke(main, ["study", "--out", str(tmp_path), "--tracks", "moon"])
    assert result.exit_code == 2 and "valid: lake, jungle, mountain" in result.output
    out = tmp_path / "study"
    result = CliRunner().invoke(main, ["study", "--out", str(out), "--address", "auto"])
    assert result.exit_code == 2 and "--address is for --executor ray" in result.output
    assert not out.exists()  # refused before anything was written


def test_study_simulations_on_ray_match_local_processes(tmp_path, monkeypatch):
    """The same grid through the Ray executor (a stand-in Ray running the tasks in this process) gives the
    same recordings and the same table as local workers."""
    from fake_ray import FakeRay
    from selforacle.study.orchestrator import Study

    monkeypatch.setattr(grid, "load_agent", lambda spec, **kw: "expert")
    fake = FakeRay()
    monkeypatch.setitem(sys.modules, "ray", fake)
    tables, logs = [], []
    for executor in ("local", "ray"):
        out = tmp_path / executor
        cfg = config(out, conditions=("fog",), max_seconds=4.0, executor=executor,
                     address="auto" if executor == "ray" else None)
        tables.append(Study(cfg, log=lambda text: None).simulate())
        logs.append(pd.read_csv(out / "grid" / "recordings" / "dave2-lake-fog" / "driving_log.csv"))
    assert fake.address == "auto"
    pd.testing.assert_frame_equal(tables[0], tables[1])
    numeric = logs[0].select_dtypes("number").columns
    pd.testing.assert_frame_equal(logs[0][numeric], logs[1][numeric])


def test_score_run_shares_one_decode_and_matches_each_monitor(tmp_path):
    import numpy as np

    from selforacle.data.recordings import load_frames, read_recording
    from selforacle.evaluation.store import ResultsStore
    from selforacle.monitors import make
    from selforacle.study.jobs import score_run

    frames = road_frames(40, seed=5)
    write_recording(tmp_path / "rec", frames)
    sae = make("sae", epochs=1, seed=0)
    sae.fit(np.stack([sae.preprocess(f) for f in frames[:30]]))
    deeproad = make("deeproad", standin="random-vgg19", input_size="64x48", pca_frames=24, pca_batch=12,
                    batch_size=8, score_stride=5)
    deeproad.fit(np.stack([deeproad.preprocess(f) for f in frames[:30]]))
    with ResultsStore(tmp_path / "results.sqlite") as store:
        sid = store.put_setting("m", "t", "c", "normal")
        store.put_frames(sid, np.arange(40), np.zeros(40, dtype=int))
        score_run(store, tmp_path / "rec", sid, {"SAE": sae, "DR": deeproad})
        rec = read_recording(tmp_path / "rec")
        for name, monitor in (("SAE", sae), ("DR", deeproad)):
            expected = monitor.score(load_frames(rec, transform=monitor.preprocess)[0])
            stored = store.scores(name)["loss"].to_numpy()
            np.testing.assert_allclose(stored, expected, rtol=1e-5, equal_nan=True)
            assert store.is_done(f"score/{name}/rec") and store.step_info(f"cost/score/{name}")["seconds"] > 0
        assert np.isfinite(store.scores("DR")["loss"].to_numpy()).sum() == 8  # every 5th frame of 40


def test_training_shares_the_pool_only_while_simulations_are_pending(tmp_path):
    from selforacle.study.orchestrator import Study

    write_recording(tmp_path / "data" / "collect-lake", road_frames(20, seed=1))
    study = Study(config(tmp_path, monitors=("sae", "dae", "lstm")), log=lambda text: None)
    pooled, in_process = [], []
    study.run_jobs = lambda jobs, func, desc: pooled.append(jobs)
    study.train_monitors = lambda: in_process.append(True) or {}
    study.trained_monitors = lambda: {}
    study.grid_table = lambda: None
    study.train_and_simulate()
    (jobs,) = pooled
    steps = [job[0] for job in jobs]
    assert steps == ["train", "train", "simulate", "simulate"] and not in_process
    assert [kind for kind, _ in jobs[0][2]] == ["sae", "dae"]  # one group per training data, largest first
    assert [kind for kind, _ in jobs[1][2]] == ["lstm"]
    for run in ("dave2-lake-nominal", "dave2-lake-fog"):  # every simulation finished: train here, on all threads
        (tmp_path / "grid" / "recordings" / run).mkdir(parents=True)
        (tmp_path / "grid" / "recordings" / run / "run.json").write_text("{}")
    pooled.clear()
    study.train_and_simulate()
    assert pooled == [] and in_process == [True]


def test_collection_runs_one_job_per_direction_and_joins_them_in_driving_order(tmp_path, monkeypatch):
    """Each direction is collected as its own job (seeded as one 'both' collection seeds it); the track's folder
    holds the normal laps, then the reverse ones, and a finished direction is not collected again."""
    import selforacle.sim.runner as runner
    from selforacle.data.recordings import RecordingWriter, read_log
    from selforacle.study.orchestrator import Study, collect_part

    calls = []

    def fake_collect(track, laps, out_dir, *, direction, seed, progress):
        calls.append((track, direction, seed))
        with RecordingWriter(out_dir, ("frame", "direction")) as w:
            for i, f in enumerate(road_frames(3 if direction == "normal" else 2, seed=seed)):
                w.write(f, steering=0.0, throttle=1.0, brake=0.0, speed=0.0, frame=i, direction=direction)

    monkeypatch.setattr(runner, "collect", fake_collect)
    study = Study(config(tmp_path, tracks=("lake", "jungle"), seed=5), log=lambda text: None)
    lake = study.collect_dirs[0]
    fake_collect("lake", 1, collect_part(lake, "normal"), direction="normal", seed=5, progress=False)  # done before
    calls.clear()
    study.collect()
    assert sorted(calls) == [("jungle", "normal", 5), ("jungle", "reverse", 6), ("lake", "reverse", 6)]
    log = read_log(lake)
    assert list(log["direction"]) == ["normal"] * 3 + ["reverse"] * 2 and list(log["frame"]) == [0, 1, 2, 0, 1]
    assert list(log["center"]) == [f"IMG/center_{i:06d}.jpg" for i in range(5)]
    assert sorted(p.name for p in tmp_path.joinpath("data").iterdir()) == ["collect-jungle", "collect-lake"]
