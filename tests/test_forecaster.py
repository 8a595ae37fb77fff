"""The forecaster kind: tree arrays equal scikit-learn, privileged columns refused, online equals offline, the file
loads without code, and on scripted runs where a visible cue precedes every failure it beats an autoencoder."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.cli import main
from selforacle.data.recordings import RecordingWriter, load_frames, read_recording
from selforacle.errors import DataError
from selforacle.evaluation.metrics import auc_arrays
from selforacle.labels import label_run, score_windows
from selforacle.monitors import load_monitor, make
from selforacle.monitors.forecaster import (
    PRIVILEGED,
    Forecaster,
    History,
    TreeArrays,
    check_inputs,
    frame_targets,
    load_run,
)
from selforacle.restarts import restart_segments
from selforacle.sim.synthetic import noise, road_frames

LABELS = {"window": 10, "reaction": 6, "healing": 10}
N = 240
CUE = 22  # frames from the cue's appearance to the failure


def scripted(seed: int, failures: list[int], distractors: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frames, misbehaviour flags and steering of a scripted run: a red marker appears at the road side CUE
    frames before each failure (8 frames of misbehaviour); noisy stretches (distractors) precede nothing."""
    frames = road_frames(N, seed=seed).copy()
    mis = np.zeros(N, dtype=int)
    steer = np.random.default_rng(seed).normal(0, 0.02, N)
    for f in failures:
        frames[f - CUE:f, 95:125, 250:290] = (230, 20, 20)
        mis[f:f + 8] = 1
    for d in distractors:
        frames[d:d + 25] = noise(frames[d:d + 25], sigma=70.0, seed=seed + d)
    return frames, mis, steer


def write_run(root, frames, mis, steer, condition: str) -> None:
    with RecordingWriter(root, ("frame", "condition", "intensity", "misbehaviour", "cte")) as w:
        for i, frame in enumerate(frames):
            w.write(frame, steering=float(steer[i]), throttle=0.3, brake=0.0, speed=20.0 + i % 5, frame=i,
                    condition=condition, intensity=0.0, misbehaviour=int(mis[i]), cte=0.0)
    (root / "run.json").write_text(json.dumps({"model": "dave2", "condition": condition, "track": "lake"}))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("fc")
    plans = {
        "train-a": (1, [60, 150, 220], [100]), "train-b": (2, [80, 190], [30, 130]),
        "train-c": (3, [50, 120, 200], [160]), "test-a": (4, [70, 170, 225], [110, 20]),
        "nominal-a": (5, [], [90]), "nominal-b": (6, [], []),
    }
    out = {}
    for name, (seed, fails, dist) in plans.items():
        frames, mis, steer = scripted(seed, fails, dist)
        write_run(base / name, frames, mis, steer, "nominal" if name.startswith("nominal") else "rain")
        out[name] = base / name
    return out


@pytest.fixture(scope="module")
def forecaster(runs):
    model = Forecaster(driving_model="dave2", max_iter=60, negative_stride=1, **LABELS)
    data = {k: load_run(v) for k, v in runs.items()}
    return model.fit_runs([data[k] for k in ("train-a", "train-b", "train-c")],
                          [data["nominal-a"], data["nominal-b"]])


def strict_auc(scores: np.ndarray, mis: np.ndarray, k: int) -> tuple[float, float]:
    from selforacle.filters import causal_mean

    labels = label_run(mis, **LABELS)
    w = score_windows(causal_mean(scores, k), labels)
    ok = np.isfinite(w)
    return auc_arrays(labels.anomalous[ok], w[ok])


def test_tree_arrays_equal_sklearn():
    from sklearn.ensemble import HistGradientBoostingClassifier

    rng = np.random.default_rng(0)
    X = rng.normal(size=(600, 5))
    X[rng.random(X.shape) < 0.1] = np.nan
    y = ((np.nan_to_num(X[:, 0]) + 0.5 * np.nan_to_num(X[:, 2]) + rng.normal(0, 0.3, 600)) > 0).astype(int)
    model = HistGradientBoostingClassifier(max_iter=30, max_leaf_nodes=9, random_state=0).fit(X, y)
    trees = TreeArrays.from_sklearn(model)
    Xt = rng.normal(size=(300, 5))
    Xt[rng.random(Xt.shape) < 0.1] = np.nan
    np.testing.assert_allclose(trees.predict_proba(Xt), model.predict_proba(Xt)[:, 1], rtol=1e-9, atol=1e-12)
    again = TreeArrays.from_state(trees.to_state())
    np.testing.assert_array_equal(again.predict_proba(Xt), trees.predict_proba(Xt))


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(sorted(PRIVILEGED)), st.lists(st.sampled_from(["sae", "lstm-trend", "mcdropout"]),
                                                     unique=True, max_size=2))
def test_privileged_columns_are_refused(column, others):
    with pytest.raises(DataError, match="privileged"):
        check_inputs([*others, column])
    with pytest.raises(DataError, match="privileged"):
        Forecaster(inputs=(*others, column.upper()))._check_params()
    assert check_inputs(others) == tuple(others)


def test_cli_refuses_a_privileged_input(runs, tmp_path):
    result = CliRunner().invoke(main, ["monitor", "train", "--kind", "forecaster", "--driving-model", "dave2",
                                       "--data", str(runs["train-a"]), "--inputs", "cte",
                                       "--out", str(tmp_path / "f.pt")])
    assert result.exit_code == 2, result.output
    assert "privileged" in result.output and not (tmp_path / "f.pt").exists()


def test_targets_are_the_anomalous_windows():
    mis = np.zeros(100, dtype=int)
    mis[60:65] = 1
    y = frame_targets(mis, 10, 6, 10)
    assert np.flatnonzero(y == 1).tolist() == list(range(60 - 16, 60 - 6))
    assert np.isnan(y[60:75]).all() and np.isnan(y[54:60]).all()  # misbehaviour, healing, reaction


def test_history_online_equals_batch():
    rng = np.random.default_rng(3)
    base = rng.normal(size=(50, 4))
    base[:7, 2] = np.nan
    batch = History.run(base)
    h = History(4)
    online = np.stack([h.push(r) for r in base])
    np.testing.assert_array_equal(online, batch)
    assert np.isnan(batch[:7, 4 + 2]).all() and np.isfinite(batch[7:, 4 + 2]).all()  # the fast mean starts at 7


def test_online_equals_offline_and_file_loads_without_code(forecaster, runs, tmp_path):
    path = tmp_path / "f.pt"
    forecaster.save(path)
    loaded = load_monitor(path)  # weights_only: no pickle of sklearn objects
    assert isinstance(loaded, Forecaster)
    offline = loaded.score_recording(runs["test-a"])
    np.testing.assert_array_equal(offline, forecaster.score_recording(runs["test-a"]))
    rec = read_recording(runs["test-a"])
    frames, _, _ = load_frames(rec)
    log = rec.log
    streams = restart_segments(log["misbehaviour"].to_numpy())
    assert streams[-1] >= 2  # the run restarts at least twice
    online, stream = [], None
    for t in range(len(rec)):
        new = t == 0 or streams[t] != streams[t - 1]  # a restart begins a new stream, the last command zeros
        stream = loaded.stream() if new else stream
        prev = None if new else log.iloc[t - 1]
        tel = {"speed": float(log["speed"].iloc[t]),
               **{c: float(prev[c]) if prev is not None else 0.0 for c in ("steering", "throttle", "brake")}}
        online.append(stream.push(frames[t], tel))
    np.testing.assert_allclose(np.asarray(online, dtype=float), offline, rtol=0, atol=1e-12)


def test_the_oracle_runs_the_forecaster(forecaster, runs):
    from selforacle.oracle import OnlineOracle

    rec = read_recording(runs["test-a"])
    frames, _, _ = load_frames(rec)
    oracle = OnlineOracle(forecaster, 0.05)
    assert oracle.needs_telemetry
    steps = [oracle.step(f, {"speed": 20.0, "steering": 0.0, "throttle": 0.3, "brake": 0.0}) for f in frames]
    assert any(s.alarm for s in steps) and not all(s.alarm for s in steps)
    with pytest.raises(DataError, match="telemetry"):
        forecaster.stream().push(frames[0])


def test_beats_an_autoencoder_on_scripted_runs(forecaster, runs):
    """The cue is learnable but not unusual; the noisy stretches are unusual but harmless."""
    test = load_run(runs["test-a"])
    f_roc, f_prc = strict_auc(forecaster.score_run(test), test.misbehaviour, forecaster.filter_k_)
    sae = make("sae", epochs=4, seed=0, calibration_split=0.2)
    train, _, _ = load_frames(read_recording(runs["nominal-a"]), transform=sae.preprocess)
    train2, _, _ = load_frames(read_recording(runs["nominal-b"]), transform=sae.preprocess)
    sae.fit(np.concatenate([train, train2]), np.repeat([0, 1], [len(train), len(train2)]))
    frames, _, _ = load_frames(read_recording(runs["test-a"]), transform=sae.preprocess)
    s_roc, s_prc = strict_auc(sae.score(frames), test.misbehaviour, sae.filter_k_)
    assert f_prc > s_prc + 0.2 and f_roc > s_roc, (f_roc, f_prc, s_roc, s_prc)


def test_nominal_threshold_and_refusals(forecaster, runs):
    per_run = [forecaster.score_run(load_run(runs[k])) for k in ("nominal-a", "nominal-b")]
    theta = forecaster.threshold(0.05)
    assert forecaster.threshold_method_ == "conformal-per-run"
    assert max(np.mean(v > theta) for v in per_run) <= 0.05 + 1e-9  # no nominal run alarms on more than 5%
    pooled = forecaster.with_filter("mean", threshold_method="conformal")
    assert pooled.threshold(0.05) <= theta
    with pytest.raises(DataError, match="labelled runs"):
        forecaster.fit(np.zeros((3, 8, 8, 3), dtype=np.uint8))
    with pytest.raises(DataError, match="no anomalous window"):
        Forecaster(**LABELS).fit_runs([load_run(runs["nominal-b"])], [load_run(runs["nominal-b"])])


def test_the_study_cross_fits_by_track_and_stores_every_run_once(runs, tmp_path):
    from types import SimpleNamespace

    from selforacle.evaluation.store import ResultsStore
    from selforacle.oracle import OnlineOracle
    from selforacle.study.forecasting import load_study_forecaster, study_forecaster
    from selforacle.study.online import monitor_for_run
    from selforacle.study.orchestrator import is_trained, monitor_file

    out = next(iter(runs.values())).parent
    cells = {"train-a": ("lake", "rain"), "train-c": ("lake", "snow"), "nominal-a": ("lake", "nominal"),
             "train-b": ("jungle", "rain"), "test-a": ("jungle", "snow"), "nominal-b": ("jungle", "nominal")}
    with ResultsStore(tmp_path / "results.sqlite") as store:
        ids = {}
        for name, (track, condition) in cells.items():
            sid = store.put_setting("dave2", track, condition, "normal", recording=name)
            mis = read_recording(runs[name]).log["misbehaviour"].to_numpy()
            store.put_frames(sid, np.arange(len(mis)), mis)
            ids[name] = sid
        study = SimpleNamespace(
            cfg=SimpleNamespace(models=("dave2",), seed=0, tracks=("lake", "jungle"), test_tracks=(),
                                forecaster_data=(), **LABELS),
            out=out, store=store, log=lambda *_: None,
            monitor_file=lambda n: monitor_file(tmp_path, n), is_trained=lambda n: is_trained(store, tmp_path, n))
        kind = study_forecaster(study, ids)
        assert set(kind.members) == {"forecaster-dave2-without-jungle", "forecaster-dave2-without-lake"}
        prov = json.loads((tmp_path / "monitors" / "forecaster-provenance.json").read_text())
        for fold in prov["folds"]:
            tracks_seen = {cells[n][0] for n in fold["train"] + fold["nominal"]}
            assert tracks_seen.isdisjoint({cells[n][0] for n in fold["test"]})
        stored = store.scores("FORECASTER")
        assert sorted(stored["setting_id"].unique()) == sorted(ids.values())
        assert len(stored) == sum(len(read_recording(runs[n]).log) for n in cells)
        lake = store.scores("FORECASTER", [ids["train-a"]])["loss"].to_numpy()
        member = kind.members["forecaster-dave2-without-lake"]
        np.testing.assert_allclose(lake, kind.normalise("forecaster-dave2-without-lake",
                                                        member.score_recording(runs["train-a"])))
        again = study_forecaster(study, ids)  # resumed: nothing refitted or stored twice
        assert len(store.scores("FORECASTER")) == len(stored) and set(again.members) == set(kind.members)
        study.cfg.tracks = ("lake", "jungle")
        loaded = load_study_forecaster(study)  # what a closed-loop worker watches with
        assert set(loaded.members) == set(kind.members)
        oracle = OnlineOracle(monitor_for_run(loaded, "dave2", "lake"), 0.05)
        assert oracle.needs_telemetry
        rec = read_recording(runs["train-a"])
        frames, _, _ = load_frames(rec)
        online, streams = [], restart_segments(rec.log["misbehaviour"].to_numpy())
        for t, frame in enumerate(frames):  # speed now, the command of the frame before
            new = t > 0 and streams[t] != streams[t - 1]
            if new:
                oracle.reset()  # what the controller does when the car restarts
            prev = rec.log.iloc[t - 1] if t and not new else None
            tel = {"speed": float(rec.log["speed"].iloc[t]),
                   **{c: float(prev[c]) if prev is not None else 0.0 for c in ("steering", "throttle", "brake")}}
            online.append(oracle.step(frame, tel).loss)
        np.testing.assert_allclose(np.asarray(online, dtype=float), lake, rtol=0, atol=1e-9)


def test_a_fresh_road_is_scored_by_the_forecaster_of_every_training_track(runs, tmp_path, monkeypatch):
    import shutil
    from types import SimpleNamespace

    from selforacle.evaluation.store import ResultsStore
    from selforacle.study.forecasting import load_study_forecaster, study_forecaster
    from selforacle.study.orchestrator import is_trained, monitor_file

    monkeypatch.setattr("selforacle.study.learning_curve.SIZES", (1,))
    out = tmp_path / "runs"
    for name, path in runs.items():
        shutil.copytree(path, out / name)
    shutil.copytree(runs["test-a"], out / "fresh-a")  # the same driving, on a road no fold learns from
    cells = {"train-a": ("lake", "rain"), "train-c": ("lake", "snow"), "nominal-a": ("lake", "nominal"),
             "train-b": ("jungle", "rain"), "test-a": ("jungle", "snow"), "nominal-b": ("jungle", "nominal"),
             "fresh-a": ("road:9", "snow")}
    with ResultsStore(tmp_path / "results.sqlite") as store:
        ids = {}
        for name, (track, condition) in cells.items():
            ids[name] = store.put_setting("dave2", track, condition, "normal", recording=name)
            mis = read_recording(out / name).log["misbehaviour"].to_numpy()
            store.put_frames(ids[name], np.arange(len(mis)), mis)
        study = SimpleNamespace(
            cfg=SimpleNamespace(models=("dave2",), seed=0, tracks=("lake", "jungle"), test_tracks=("road:9",), forecaster_data=(),
                                **LABELS),
            out=out, store=store, log=lambda *_: None,
            monitor_file=lambda n: monitor_file(tmp_path, n), is_trained=lambda n: is_trained(store, tmp_path, n))
        kind = study_forecaster(study, ids)
        assert set(kind.members) == {"forecaster-dave2-without-jungle", "forecaster-dave2-without-lake",
                                     "forecaster-dave2-all-tracks"}
        prov = json.loads((tmp_path / "monitors" / "forecaster-provenance.json").read_text())
        assert prov["fresh_tracks"] == ["road:9"]
        fresh = next(f for f in prov["folds"] if f["forecaster"] == "forecaster-dave2-all-tracks")
        assert fresh["test"] == ["fresh-a"]
        assert sorted(fresh["train"]) == ["test-a", "train-a", "train-b", "train-c"]
        assert sorted(fresh["nominal"]) == ["nominal-a", "nominal-b"]  # the threshold: training tracks only
        assert all("fresh-a" not in f["train"] + f["nominal"] for f in prov["folds"])
        member = kind.members["forecaster-dave2-all-tracks"]
        np.testing.assert_allclose(store.scores("FORECASTER", [ids["fresh-a"]])["loss"].to_numpy(),
                                   kind.normalise("forecaster-dave2-all-tracks", member.score_recording(out / "fresh-a")))
        loaded = load_study_forecaster(study)
        assert set(loaded.members) == set(kind.members)
        assert loaded.for_run("dave2", "road:9").model == "forecaster-dave2-all-tracks"
        assert loaded.for_run("dave2", "lake").model == "forecaster-dave2-without-lake"
        # the learning curve (sizes 1 and all here): a forecaster of the first track only scores the fresh road
        assert store.step_info("report/learning-curve") == {"sizes": [1, 2], "tracks": ["lake", "jungle"]}
        first = store.scores("FORECASTER@1")
        assert set(first["setting_id"]) == {ids["fresh-a"]} and first["loss"].notna().all()
        from selforacle.evaluation.study_results import (
            Evaluation,
            Labelling,
            MonitorInfo,
            learning_curve_rows,
        )

        info = MonitorInfo("forecaster", "FORECASTER", filter_k=1, thetas={0.05: 1.0, 0.01: 2.0})
        ev = Evaluation(store, {"forecaster": info}, Labelling(**LABELS), models=("dave2",), tracks=["road:9"])
        curve = learning_curve_rows(ev)
        assert list(curve["training_tracks"]) == [1, 2] and curve["auc_prc"].between(0, 1).all()
        assert curve["roads"].tolist() == [1, 1] and curve["auc_prc_road_lo"].isna().all()  # one fresh road


def _stored_study(root, runs, cells, fresh_tracks=()):
    """A study folder at `root`: the fixture's recordings as its runs, a results store naming their cells."""
    import shutil

    from selforacle.evaluation.step_keys import FRESH_TRACKS
    from selforacle.evaluation.store import ResultsStore

    ids = {}
    with ResultsStore(root / "results.sqlite") as store:
        for name, (track, condition) in cells.items():
            shutil.copytree(runs[name.split(".")[0]], root / name)
            ids[name] = store.put_setting("dave2", track, condition, "normal", recording=name)
            mis = read_recording(root / name).log["misbehaviour"].to_numpy()
            store.put_frames(ids[name], np.arange(len(mis)), mis)
        store.mark_done(FRESH_TRACKS, tracks=list(fresh_tracks))
    return ids


def test_another_study_s_runs_train_every_fold_that_scores_none_of_their_tracks(runs, tmp_path):
    from types import SimpleNamespace

    from selforacle.evaluation.store import ResultsStore
    from selforacle.study.forecasting import study_forecaster
    from selforacle.study.orchestrator import is_trained, monitor_file

    own, other = tmp_path / "own", tmp_path / "other"
    own.mkdir(), other.mkdir()
    ids = _stored_study(own, runs, {"train-a": ("lake", "rain"), "train-c": ("lake", "snow"),
                                    "nominal-a": ("lake", "nominal"), "train-b": ("jungle", "rain"),
                                    "test-a": ("jungle", "snow"), "nominal-b": ("jungle", "nominal")})
    _stored_study(other, runs, {"train-c.o": ("road:3", "snow"), "nominal-b.o": ("road:3", "nominal"),
                                "test-a.o": ("lake", "snow"), "train-a.fresh": ("road:7", "rain")},
                  fresh_tracks=("road:7",))
    def listing():  # every file but SQLite's shared-memory and log files of a read-only connection
        return sorted((p.relative_to(other), p.stat().st_mtime_ns) for p in other.rglob("*")
                      if not p.name.endswith(("-shm", "-wal")))

    before = listing()
    with ResultsStore(own / "results.sqlite") as store:
        study = SimpleNamespace(
            cfg=SimpleNamespace(models=("dave2",), seed=0, tracks=("lake", "jungle"), test_tracks=(),
                                forecaster_data=(other,), **LABELS),
            out=own, store=store, log=lambda *_: None,
            monitor_file=lambda n: monitor_file(own, n), is_trained=lambda n: is_trained(store, own, n))
        study_forecaster(study, ids)
        prov = {f["forecaster"]: f for f in
                json.loads((own / "monitors" / "forecaster-provenance.json").read_text())["folds"]}
        without_lake, without_jungle = prov["forecaster-dave2-without-lake"], prov["forecaster-dave2-without-jungle"]
        # the other study's lake run never trains the fold that scores lake; its fresh road trains none
        assert sorted(without_lake["train"]) == ["1-other/train-c.o", "test-a", "train-b"]
        assert sorted(without_lake["nominal"]) == ["1-other/nominal-b.o", "nominal-b"]
        assert sorted(without_jungle["train"]) == ["1-other/test-a.o", "1-other/train-c.o", "train-a", "train-c"]
        assert all(not n.startswith("1-other/") for f in prov.values() for n in f["test"])
        assert sorted(store.scores("FORECASTER")["setting_id"].unique()) == sorted(ids.values())
        assert listing() == before  # read only
        first = store.scores("FORECASTER")["loss"].to_numpy()
        trained = store.step_info("monitor/forecaster-dave2-without-lake")
        study_forecaster(study, ids)  # resumed with the same data: nothing trained again
        assert store.step_info("monitor/forecaster-dave2-without-lake") == trained
        driven, other_kind = "closed-loop/handover/forecaster/0.05/train-a", "closed-loop/handover/sae/0.05/train-a"
        store.mark_done(driven, action="handover")
        store.mark_done(other_kind, action="handover")
        study.cfg.forecaster_data = ()  # without the other study: trained again on the study's own runs
        study_forecaster(study, ids)
        assert not store.is_done(driven) and store.is_done(other_kind)  # its runs are driven again, no other's
        assert store.step_info("monitor/forecaster-dave2-without-lake")["runs"] == ["nominal-b", "test-a", "train-b"]
        assert not np.array_equal(store.scores("FORECASTER")["loss"].to_numpy(), first)
        dave2_only = tmp_path / "dave2-only"
        dave2_only.mkdir()
        _stored_study(dave2_only, runs, {"train-c": ("road:3", "snow")})
        study.cfg.models = ("epoch",)
        for bad, match in ((own, "own folder"), (tmp_path, "no study folder"), (dave2_only, "no training-track")):
            study.cfg.forecaster_data = (bad,)
            with pytest.raises(DataError, match=match):
                study_forecaster(study, ids)


def test_cli_trains_scores_and_describes_a_forecaster(runs, tmp_path):
    out = tmp_path / "f.pt"
    cli = CliRunner()
    result = cli.invoke(main, ["monitor", "train", "--kind", "forecaster", "--driving-model", "dave2", "--data",
                               *(str(runs[k]) for k in ("train-a", "train-b", "train-c", "nominal-a", "nominal-b")),
                               "--labelling", "10,6,10", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "3 labelled and 2 nominal runs" in result.output
    info = cli.invoke(main, ["monitor", "info", str(out), "--json"])
    assert info.exit_code == 0 and json.loads(info.output)["kind"] == "forecaster"
    scores = tmp_path / "s.csv"
    result = cli.invoke(main, ["monitor", "score", "--monitor", str(out), "--data", str(runs["test-a"]),
                               "--out", str(scores)])
    assert result.exit_code == 0, result.output
    import pandas as pd

    table = pd.read_csv(scores)
    np.testing.assert_allclose(table["loss"].to_numpy(), load_monitor(out).score_recording(runs["test-a"]))
    wrong = cli.invoke(main, ["monitor", "train", "--kind", "sae", "--data", str(runs["nominal-a"]),
                              "--inputs", "x.pt", "--out", str(tmp_path / "s.pt")])
    assert wrong.exit_code == 2 and "--inputs does not apply to --kind sae" in wrong.output


def test_the_controller_gives_the_oracle_the_last_command(forecaster, runs):
    from selforacle.control import Controller
    from selforacle.oracle import OnlineOracle

    seen = []

    class Spy(OnlineOracle):
        def step(self, frame, telemetry=None):
            seen.append(dict(telemetry))
            return super().step(frame, telemetry)

    frames, _, _ = load_frames(read_recording(runs["test-a"]))
    controller = Controller(lambda f, t: (0.25, 0.5), Spy(forecaster, 0.05))
    for f in frames[:3]:
        controller.step(f, {"speed": 12.0})
    assert seen[0] == {"speed": 12.0, "steering": 0.0, "throttle": 0.0, "brake": 0.0}
    assert seen[2]["steering"] == 0.25 and seen[2]["speed"] == 12.0


def test_a_healed_or_handed_over_run_gives_the_oracle_the_driving_models_own_command(forecaster, runs):
    from selforacle.control import Controller
    from selforacle.oracle import OnlineOracle

    seen = []

    class AlwaysAlarm(OnlineOracle):
        def step(self, frame, telemetry=None):
            seen.append(dict(telemetry))
            import dataclasses

            return dataclasses.replace(super().step(frame, telemetry), state="alarm", healing=True,
                                       episode_start=len(seen) == 1)

    frames, _, _ = load_frames(read_recording(runs["test-a"]))
    controller = Controller(lambda f, t: (0.25, 0.5), AlwaysAlarm(forecaster, 0.05), healing="handover",
                            fallback=lambda f, t: (-0.5, 0.1), takeover_frames=2)
    applied = [controller.step(f, {"speed": 12.0}) for f in frames[:6]]
    assert applied[-1].fallback and applied[-1].steering == -0.5  # the fallback drives ...
    assert all(t["steering"] == 0.25 and t["throttle"] == 0.5 for t in seen[1:])  # ... the oracle sees the model

