"""White-box monitors (mcdropout, ensemble, attention): behaviour on frames unlike the training frames, files,
and the driving-model check."""

import json

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from selforacle.cli import main
from selforacle.errors import DataError
from selforacle.monitors import load_monitor, make
from selforacle.oracle import OnlineOracle
from selforacle.sdc.model_input import DrivingPreprocessing, to_tensor_layout
from selforacle.sdc.models import DAVE2
from selforacle.sdc.weights import save_model
from selforacle.sim.synthetic import darken, road_frames, write_recording


@pytest.fixture(scope="module")
def raw_frames():
    return road_frames(48, seed=3)


@pytest.fixture(scope="module")
def trained_dave2(tmp_path_factory, raw_frames):
    """A DAVE-2 trained briefly on road frames only (steering: the road's left-right brightness balance)."""
    torch.manual_seed(0)
    prep = DrivingPreprocessing()
    yuv = np.stack([prep(f) for f in raw_frames])
    x = torch.from_numpy(to_tensor_layout(yuv))
    left, right = x[:, 0, :, :100].mean((1, 2)), x[:, 0, :, 100:].mean((1, 2))
    y = ((right - left) / 40.0).clamp(-1, 1)
    model = DAVE2()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    model.train()
    for _step in range(60):
        idx = torch.randint(0, len(x), (16,))
        loss = torch.nn.functional.mse_loss(model(x[idx]), y[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    path = tmp_path_factory.mktemp("driver") / "dave2-road.pt"
    save_model(path, "dave2", model, preprocessing=prep)
    return path


def _prepared(monitor, frames):
    return np.stack([monitor.preprocess(f) for f in frames])


def test_mcdropout_variance_higher_on_unlike_frames(trained_dave2, raw_frames):
    m = make("mcdropout", driving_model=str(trained_dave2), passes=16)
    like = m._score(_prepared(m, raw_frames[:24]), np.zeros(24, int))
    unlike = m._score(_prepared(m, darken(raw_frames[:24])), np.zeros(24, int))
    assert (like > 0).all()
    assert np.median(unlike) > 2 * np.median(like)


def test_attention_differs_on_unlike_frames(trained_dave2, raw_frames):
    m = make("attention", driving_model=str(trained_dave2), smoothgrad_samples=4)
    like = m.maps(_prepared(m, raw_frames[:12]), np.arange(12))
    unlike = m.maps(_prepared(m, darken(raw_frames[:12])), np.arange(12))
    # two halves of the road frames attend alike; the unlike frames' attention is further from them
    within = (like[:6].mean(0) - like[6:].mean(0)).abs().mean()
    between = (like.mean(0) - unlike.mean(0)).abs().mean()
    assert between > 2 * within
    scores = m._score(_prepared(m, raw_frames[:12]), np.zeros(12, int))
    assert np.isfinite(scores).all() and (scores > 0).all()


@pytest.mark.parametrize("kind,extra", [("mcdropout", {"passes": 4}), ("attention", {"smoothgrad_samples": 2}),
                                        ("attention", {"map_score": "derivative", "smoothgrad_samples": 2})])
def test_fit_save_load_stream_and_mismatch(kind, extra, trained_dave2, raw_frames, tmp_path):
    m = make(kind, driving_model=str(trained_dave2), **extra)
    frames = _prepared(m, raw_frames)
    m.fit(frames)
    s = m.score(frames)
    assert np.isnan(s[: m.context_frames]).all() and np.isfinite(s[m.context_frames:]).all()
    path = tmp_path / f"{kind}.pt"
    m.save(path)
    torch.load(path, weights_only=True)  # no code runs
    loaded = load_monitor(path)
    np.testing.assert_allclose(loaded.score(frames), s, rtol=1e-6, equal_nan=True)
    assert loaded.info()["driving_model"]["sha256"] == m.driver.hash
    loaded.check_driving_model(str(trained_dave2))  # the same weights: accepted
    with pytest.raises(DataError, match="made for driving model dave2"):
        loaded.check_driving_model("dave2")  # same architecture, other weights (the shipped ones)
    oracle = OnlineOracle(loaded, 0.05)
    steps = [oracle.step(f) for f in raw_frames[:4]]
    assert all(st.state in ("normal", "warning", "alarm") for st in steps)
    assert steps[-1].loss is not None


def test_mcdropout_scopes_agree_where_the_only_dropout_is_last(raw_frames):
    a = make("mcdropout", driving_model="dave2", passes=4, scope="all")
    b = make("mcdropout", driving_model="dave2", passes=4, scope="last")
    frames = _prepared(a, raw_frames[:6])
    np.testing.assert_allclose(a._score(frames, np.zeros(6, int)), b._score(frames, np.zeros(6, int)))


def test_chauffeur_context_and_stride(raw_frames):
    m = make("mcdropout", driving_model="chauffeur", passes=3, score_stride=4, scope="last")
    frames = _prepared(m, raw_frames[:30])
    s = m._score(frames, np.zeros(30, int))
    scored = np.flatnonzero(np.isfinite(s))
    assert m.context_frames == 9
    assert list(scored) == [i for i in range(0, 30, 4) if i >= 9]


def test_ensemble_trains_members_caches_them_and_scores(tmp_path, monkeypatch, raw_frames):
    monkeypatch.setenv("SELFORACLE_CACHE", str(tmp_path / "cache"))
    rec = tmp_path / "nominal"
    write_recording(rec, raw_frames)
    m = make("ensemble", driving_model="dave2", members=2, training_data=[str(rec)], member_epochs=1,
             member_samples_per_epoch=16)
    frames = _prepared(m, raw_frames)
    m.fit(frames)
    s = m.score(frames)
    assert (s > 0).all()
    assert len(list((tmp_path / "cache" / "ensemble").glob("dave2-*.pt"))) == 2
    again = make("ensemble", driving_model="dave2", members=2, training_data=[str(rec)], member_epochs=1,
                 member_samples_per_epoch=16).fit(frames)
    assert again.training_["members_from_cache"] == 2
    np.testing.assert_allclose(again.score(frames), s)
    m.save(tmp_path / "ens.pt")
    np.testing.assert_allclose(load_monitor(tmp_path / "ens.pt").score(frames), s)


def test_cli_white_box_train_info_and_mismatch(tmp_path, raw_frames):
    rec = tmp_path / "nominal"
    write_recording(rec, raw_frames)
    out = tmp_path / "mc.pt"
    runner = CliRunner()
    result = runner.invoke(main, ["monitor", "train", "--kind", "mcdropout", "--driving-model", "dave2", "--passes", "4",
                                  "--data", str(rec), "--out", str(out), "--threshold-method", "conformal"])
    assert result.exit_code == 0, result.output
    info = runner.invoke(main, ["monitor", "info", str(out)])
    assert "driving model: dave2" in info.output and "threshold method: conformal" in info.output
    assert "KS statistic" in info.output
    scores = tmp_path / "s.csv"
    bad = runner.invoke(main, ["monitor", "score", "--monitor", str(out), "--data", str(rec), "--out", str(scores),
                               "--driving-model", "epoch"])
    assert bad.exit_code == 2 and "made for driving model dave2" in bad.output and not scores.exists()
    (rec / "run.json").write_text(json.dumps({"model": "chauffeur"}))
    bad = runner.invoke(main, ["monitor", "score", "--monitor", str(out), "--data", str(rec), "--out", str(scores)])
    assert bad.exit_code == 2 and "driven by chauffeur" in bad.output
    (rec / "run.json").unlink()
    ok = runner.invoke(main, ["monitor", "score", "--monitor", str(out), "--data", str(rec), "--out", str(scores),
                              "--driving-model", "dave2"])
    assert ok.exit_code == 0, ok.output
    for args in (["--kind", "mcdropout"], ["--kind", "sae", "--driving-model", "dave2"],
                 ["--kind", "attention", "--driving-model", "dave2", "--passes", "3"]):
        r = runner.invoke(main, ["monitor", "train", *args, "--data", str(rec), "--out", str(tmp_path / "x.pt")])
        assert r.exit_code == 2, (args, r.output)


@pytest.mark.parametrize("kind,extra", [
    ("mcdropout", {"driving_model": "chauffeur", "passes": 3, "scope": "last", "score_stride": 12}),
    ("attention", {"map_score": "derivative", "smoothgrad_samples": 2, "score_stride": 6}),
])
def test_scoring_from_the_frames_read_equals_scoring_every_frame(kind, extra, trained_dave2, raw_frames):
    """The study decodes only `score_mask`'s frames of a run (the scored ones and their predecessors)."""
    extra = dict(extra)
    stride = extra.pop("score_stride")
    m = make(kind, **{"driving_model": str(trained_dave2), "calibration_split": 0.5, **extra})
    frames = _prepared(m, raw_frames)
    groups = np.repeat([0, 1], 24)
    m.fit(frames)
    m.score_stride = stride  # calibrated on every frame (too few strided ones here), scored at the stride
    mask = m.score_mask(groups)
    assert 0 < mask.sum() < len(frames) // 2
    np.testing.assert_allclose(m.score_rows(frames[mask], np.flatnonzero(mask), groups), m.score(frames, groups),
                               rtol=1e-6, equal_nan=True)
    with pytest.raises(NotImplementedError, match="score_rows"):
        m.score_selected(frames[mask])
