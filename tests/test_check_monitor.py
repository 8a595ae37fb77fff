"""`check_monitor` on every registered kind (the example plugin of examples/own_monitor.py, installed through the
entry-point group, too) and on the study's kinds that can be built on their own: fit and score, stream equals
batch with restarts, save/load, refusal of wrong input, determinism. Every build is tiny (few frames, small
inputs, one epoch, few passes) so that the file runs in a few minutes on one core."""

from __future__ import annotations

import ast
import contextlib
import itertools
import json
import os
import textwrap
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from selforacle.data.recordings import RecordingWriter, load_frames, read_recording
from selforacle.errors import DataError
from selforacle.monitor_checks import (
    CHECKS,
    REFUSAL_ALLOWLIST,
    CheckFailed,
    check_monitor,
    write_check_recording,
)
from selforacle.monitors import make, registry
from selforacle.restarts import restart_segments
from selforacle.sim.synthetic import road_frames, write_recording

REPO = Path(__file__).resolve().parent.parent
#: Small inputs for the image monitors (the default is 80x160).
SMALL = {"height": 40, "width": 80, "epochs": 1, "batch_size": 32, "seed": 0}
HORIZON = 6  # the trend variants' horizon (the study's 60 needs longer streams)
TREND = {"trend_window": 4}


class Env:
    """What the builds share: nominal frames and recording, the forecaster's labelled runs, a folder per build."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.nominal = road_frames(64, seed=1)
        self.nominal_dir = root / "nominal"
        write_recording(self.nominal_dir, self.nominal)
        self._runs: dict[str, Path] | None = None
        self._counter = itertools.count()

    def fresh(self, name: str) -> Path:
        path = self.root / f"{name}-{next(self._counter)}"
        path.mkdir()
        return path

    def fit(self, kind: str, **params: Any) -> Any:
        m = make(kind, **params)
        return m.fit(np.stack([m.preprocess(f) for f in self.nominal]))

    @property
    def runs(self) -> dict[str, Path]:
        """Labelled runs for the forecaster, as tests/test_forecaster.py's: a red cue 14 frames before each failure."""
        if self._runs is None:
            self._runs = {}
            for name, seed, failures in (("train-a", 11, [40, 95]), ("train-b", 12, [60]), ("nominal-a", 13, []),
                                         ("nominal-b", 14, [])):
                frames = road_frames(110, seed=seed).copy()
                mis = np.zeros(len(frames), dtype=int)
                for f in failures:
                    frames[f - 14:f, 95:125, 250:290] = (230, 20, 20)
                    mis[f:f + 6] = 1
                steer = np.random.default_rng(seed).normal(0, 0.02, len(frames))
                root = self.root / "runs" / name
                with RecordingWriter(root, ("frame", "misbehaviour")) as w:
                    for i, frame in enumerate(frames):
                        w.write(frame, steering=float(steer[i]), throttle=0.3, brake=0.0, speed=18.0 + i % 5,
                                frame=i, misbehaviour=int(mis[i]))
                (root / "run.json").write_text(json.dumps({"model": "dave2", "track": "lake"}))
                self._runs[name] = root
        return self._runs

    def forecaster(self) -> Any:
        from selforacle.monitors.forecaster import Forecaster, load_run

        data = {k: load_run(v) for k, v in self.runs.items()}
        model = Forecaster(driving_model="dave2", max_iter=20, negative_stride=1, window=10, reaction=6, healing=10)
        return model.fit_runs([data["train-a"], data["train-b"]], [data["nominal-a"], data["nominal-b"]])


@contextlib.contextmanager
def ensemble_cache(path: Path):
    """The ensemble's members cached in `path` only (a fresh folder: the members are trained, not reused)."""
    before = os.environ.get("SELFORACLE_CACHE")
    os.environ["SELFORACLE_CACHE"] = str(path)
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("SELFORACLE_CACHE", None)
        else:
            os.environ["SELFORACLE_CACHE"] = before


def mcdropout(env: Env, stride: int = 1, **params: Any) -> Any:
    m = env.fit("mcdropout", driving_model="dave2", passes=4, score_stride=stride, calibration_split=0.5,
                **params)
    m.online_stride = stride  # online, a strided member scores what offline scoring scores (the study sets it)
    return m


def ensemble(env: Env) -> Any:
    with ensemble_cache(env.fresh("cache")):
        return env.fit("ensemble", driving_model="dave2", members=2, member_epochs=1, member_samples_per_epoch=16,
                       training_data=[str(env.nominal_dir)])


#: How to build a tiny fitted monitor of each registered kind.
RECIPES: dict[str, Callable[[Env], Any]] = {
    "sae": lambda env: env.fit("sae", hidden=16, **SMALL),
    "dae": lambda env: env.fit("dae", hidden=(32, 16, 8, 16, 32), **SMALL),
    "cae": lambda env: env.fit("cae", channels=(8, 8, 8), **SMALL),
    "vae": lambda env: env.fit("vae", hidden=32, latent=4, **SMALL),
    "lstm": lambda env: env.fit("lstm", sequence_length=3, channels=(8, 8, 8), code=16, hidden=16, **SMALL),
    # DeepRoad with its documented stand-in (random VGG19 features), small inputs and few PCA frames
    "deeproad": lambda env: env.fit("deeproad", standin="random-vgg19", input_size="48x32", pca_frames=24,
                                    pca_batch=12, seed=0),
    "vae-mahalanobis": lambda env: env.fit("vae-mahalanobis", hidden=32, latent=4, **SMALL),
    "sae-gradient": lambda env: env.fit("sae-gradient", hidden=16, **SMALL),
    "sae-anisotropy": lambda env: env.fit("sae-anisotropy", hidden=16, **SMALL),
    "sae-camera": lambda env: env.fit("sae-camera", hidden=16, **SMALL),
    # the white-box kinds watch the shipped DAVE-2; MC-Dropout strided as in the quick study
    "mcdropout": lambda env: mcdropout(env, stride=2),
    "ensemble": ensemble,
    "attention": lambda env: env.fit("attention", driving_model="dave2", smoothgrad_samples=2, calibration_split=0.5),
    "attention-derivative": lambda env: env.fit("attention-derivative", driving_model="dave2", smoothgrad_samples=2,
                                                calibration_split=0.5),
    "forecaster": lambda env: env.forecaster(),
}


# -- the study's kinds, as the study builds them (study.kinds, study.forecasting) ---------------------------------
class Offline:
    """A study kind's online object for one run (`for_model`, `for_run`) with the offline scoring of that run that
    the study stores: `preprocess` + `score` of its member on the common scale, or `score_recording` (a kind that
    reads the telemetry, or one made of parts that prepare frames differently)."""

    def __init__(self, online: Any, score_recording: Callable[[Path], np.ndarray] | None = None) -> None:
        self.online = online
        self.filter_k_ = online.filter_k_
        self.display_name = online.display_name
        self.reads_telemetry, self.scores_recordings = bool(online.reads_telemetry), score_recording is not None
        if score_recording is not None:
            self.score_recording = score_recording
        elif hasattr(online, "member"):
            self.preprocess = online.member.preprocess
            self.score = online.score

    def threshold(self, epsilon: float) -> float:
        return self.online.threshold(epsilon)

    def stream(self) -> Any:
        return self.online.stream()


def _streams(folder: Path) -> np.ndarray:
    return restart_segments(read_recording(folder).log["misbehaviour"].to_numpy())


def trend_kind(env: Env, base: str) -> Any:
    from selforacle.study.trends import trend_variant

    return trend_variant(f"{base}-trend", RECIPES_TREND_BASES[base](env), HORIZON)


RECIPES_TREND_BASES: dict[str, Callable[[Env], Any]] = {
    "sae": lambda env: env.fit("sae", hidden=16, calibration_split=0.5, **TREND, **SMALL),
    "lstm": lambda env: env.fit("lstm", sequence_length=3, channels=(8, 8, 8), code=16, hidden=16,
                                calibration_split=0.5, **TREND, **SMALL),
    "mcdropout": lambda env: mcdropout(env, stride=2, **TREND),
}


def by_driving_model(kind: str, member: Any) -> Offline:
    from selforacle.study.whitebox import ByDrivingModel

    return Offline(ByDrivingModel(kind, {"dave2": member}).for_model("dave2"))


def mcdropout_trend(env: Env) -> Offline:
    from selforacle.study.trends import trend_variant
    from selforacle.study.whitebox import ByDrivingModel

    kind = trend_variant("mcdropout-trend", ByDrivingModel("mcdropout", {"dave2": mcdropout(env, 2, **TREND)}), HORIZON)
    return Offline(kind.for_model("dave2"))


def combo(env: Env) -> Offline:
    """`combo` = z(mcdropout-trend) + z(lstm-trend); offline each part scores the run with its own preprocessing
    and the sum is `Combination.losses`, as the study derives it from the parts' stored values."""
    from selforacle.study.combination import Combination
    from selforacle.study.trends import trend_variant
    from selforacle.study.whitebox import ByDrivingModel

    wb = trend_variant("mcdropout-trend", ByDrivingModel("mcdropout", {"dave2": mcdropout(env, 2, **TREND)}), HORIZON)
    ae = trend_kind(env, "lstm")
    kind = Combination(wb, ae)
    online = kind.for_model("dave2")

    def score_recording(folder: Path) -> np.ndarray:
        return kind.losses(online.whitebox.score(*_prepared_and_streams(online.whitebox.member, folder)),
                           ae.score(*_prepared_and_streams(ae, folder)))

    return Offline(online, score_recording)


def _prepared_and_streams(monitor: Any, folder: Path) -> tuple[np.ndarray, np.ndarray]:
    frames, _, _ = load_frames(read_recording(folder), transform=monitor.preprocess)
    return frames, _streams(folder)


def held_out_track(env: Env) -> Offline:
    """The study's forecaster kind: the member that left the run's track out watches it, on the common scale."""
    from selforacle.monitors.forecaster import fold_name
    from selforacle.study.forecasting import ByHeldOutTrack

    kind = ByHeldOutTrack("forecaster", {fold_name("dave2", "jungle"): env.forecaster()})
    online = kind.for_run("dave2", "jungle")
    return Offline(online, lambda folder: kind.normalise(online.model, online.member.score_recording(folder)))


STUDY_RECIPES: dict[str, Callable[[Env], Any]] = {
    "sae-trend": lambda env: trend_kind(env, "sae"),
    "lstm-trend": lambda env: trend_kind(env, "lstm"),
    "mcdropout (one driving model)": lambda env: by_driving_model("mcdropout", mcdropout(env, stride=2)),
    "mcdropout-trend (one driving model)": mcdropout_trend,
    "combo": combo,
    "forecaster (by held-out track)": held_out_track,
}


# -- fixtures -----------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def env(tmp_path_factory) -> Env:
    return Env(tmp_path_factory.mktemp("check-monitor"))


@pytest.fixture(scope="module")
def recording(env) -> Path:
    root = write_check_recording(env.root / "check-run", frames=120, run={"model": "dave2", "track": "jungle"})
    assert restart_segments(read_recording(root).log["misbehaviour"].to_numpy())[-1] == 2
    return root


def example_plugin_source() -> str:
    """The monitor class of examples/own_monitor.py and its imports, as a plugin package would ship them (the
    example's script part, which fits and scores, left out)."""
    tree = ast.parse((REPO / "examples" / "own_monitor.py").read_text())
    keep = [n for n in tree.body if isinstance(n, ast.Import | ast.ImportFrom)
            or (isinstance(n, ast.ClassDef) and n.name == "ColourShift")]
    return ast.unparse(ast.Module(body=keep, type_ignores=[]))


@pytest.fixture()
def example_plugin(tmp_path, monkeypatch):
    """examples/own_monitor.py's ColourShift installed the way pip would (a package, its .dist-info and an entry
    point in the `selforacle.monitors` group), as tests/test_plugins.py installs its plugin."""
    site = tmp_path / "site"
    (site / "so_colour_shift").mkdir(parents=True)
    (site / "so_colour_shift" / "__init__.py").write_text(example_plugin_source())
    info = site / "so_colour_shift-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: so-colour-shift\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(textwrap.dedent("""\
        [selforacle.monitors]
        colour-shift = so_colour_shift:ColourShift
        """))
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setattr(registry, "REGISTRY", dict(registry.REGISTRY))
    monkeypatch.setattr(registry, "_plugins_loaded", False)
    return site


# -- the tests ----------------------------------------------------------------------------------------------------
def run_checks(build: Callable[[], Any], recording: Path, tmp_path: Path, name: str):
    report = check_monitor(build, recording, tmp_dir=tmp_path, name=name)
    assert set(report.passed) | set(report.skipped) == set(CHECKS), report
    assert not report.allowed, report.allowed  # nothing allowlisted at present
    assert report.details["stream_loss_agreement"] >= 0.99 and report.details["scored_frames"] > 0
    return report


@pytest.mark.parametrize("kind", registry.kinds())
def test_every_registered_kind_passes_check_monitor(kind, env, recording, tmp_path):
    assert kind in RECIPES, f"no tiny build of kind {kind!r} in RECIPES: add one (check_monitor runs on every kind)"
    report = run_checks(lambda: RECIPES[kind](env), recording, tmp_path, kind)
    assert report.passed == list(CHECKS)  # every registered kind has a file format


def test_the_example_plugin_passes_check_monitor(example_plugin, env, recording, tmp_path):
    assert "colour-shift" in registry.kinds()
    assert registry.spec("colour-shift").entry_point == "so_colour_shift:ColourShift"
    report = run_checks(lambda: env.fit("colour-shift", seed=0), recording, tmp_path, "colour-shift")
    assert report.passed == list(CHECKS)


@pytest.mark.parametrize("kind", list(STUDY_RECIPES))
def test_the_study_kinds_pass_check_monitor(kind, env, recording, tmp_path):
    report = run_checks(lambda: STUDY_RECIPES[kind](env), recording, tmp_path, kind)
    if kind.endswith("-trend"):  # a plain trend variant is a monitor with a file
        assert report.passed == list(CHECKS)
    else:
        assert "no file format" in report.skipped["save"]


def test_the_study_kinds_checked_cover_every_kind_of_study_kind():
    """A trend variant, a kind per driving model (and its trend), the combination and the forecaster's held-out
    tracks: each way the study builds a kind from monitors is checked at least once."""
    from selforacle.study.config import study_choices
    from selforacle.study.kinds import COMBO, COMBO_PARTS, TREND_KINDS, WHITEBOX_KINDS

    choices, checked = set(study_choices()), {k.split(" ")[0] for k in STUDY_RECIPES}
    assert checked <= choices and set(registry.kinds()) <= choices
    assert {COMBO, *COMBO_PARTS, "sae-trend", "forecaster"} <= checked
    assert checked & set(WHITEBOX_KINDS) and len(checked & set(TREND_KINDS)) >= 3


def test_the_recording_restarts_and_carries_telemetry(recording):
    log = read_recording(recording).log
    streams = restart_segments(log["misbehaviour"].to_numpy())
    assert streams[-1] == 2 and min(np.bincount(streams)) >= 30
    assert log["speed"].std() > 0 and log["steering"].std() > 0 and log["throttle"].std() > 0
    with pytest.raises(DataError, match="too few"):
        write_check_recording(recording.parent / "short", frames=20)


class Faulty:
    """A fitted monitor with one fault that a check must catch: its stream outlives a restart (the oracle's reset
    does not begin a new one), or its `score` takes any array."""

    def __init__(self, inner: Any, fault: str) -> None:
        self.inner, self.fault, self.stream_ = inner, fault, None

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def stream(self) -> Any:
        if self.fault != "stream":
            return self.inner.stream()
        self.stream_ = self.stream_ or self.inner.stream()
        return self.stream_

    def score(self, frames: np.ndarray, groups: np.ndarray | None = None) -> np.ndarray:
        return np.zeros(len(frames)) if self.fault == "score" else self.inner.score(frames, groups)


def test_the_checks_catch_faults(env, recording, tmp_path):
    lstm = RECIPES["lstm"](env)
    with pytest.raises(CheckFailed, match="lstm: check 'stream' failed: .*frames scored only"):
        check_monitor(lambda: Faulty(lstm, "stream"), recording, tmp_dir=tmp_path, name="lstm", checks=("stream",))
    seeds = itertools.count()
    with pytest.raises(CheckFailed, match="'determinism' failed: a second build with the same seed scores otherwise"):
        check_monitor(lambda: env.fit("sae", hidden=16, **{**SMALL, "seed": next(seeds)}), recording,
                      tmp_dir=tmp_path, checks=("determinism",))
    with pytest.raises(CheckFailed, match="'refusal' failed: score: a 2-D array .* was accepted"):
        check_monitor(lambda: Faulty(lstm, "score"), recording, tmp_dir=tmp_path, checks=("refusal",))
    cases = ("score: a 2-D array", "score: float frames", "score: an empty batch")
    report = check_monitor(lambda: Faulty(lstm, "score"), recording, tmp_dir=tmp_path, checks=("refusal",),
                           allow=dict.fromkeys(cases, "a test of the allowlist"))
    assert set(report.allowed) == set(cases) and report.passed == ["refusal"]
    assert REFUSAL_ALLOWLIST == {}
