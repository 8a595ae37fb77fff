import numpy as np
import pytest
import torch
from sklearn.metrics import roc_auc_score

from selforacle.errors import DataError, NotFittedError, UnknownIdError
from selforacle.monitors import kinds, load_monitor, make
from selforacle.monitors.calibration import calibration_mask, choose_filter_k
from selforacle.oracle import OnlineOracle
from selforacle.sim.synthetic import CORRUPTIONS, road_frames

KINDS = ["sae", "dae", "cae", "vae", "lstm"]


@pytest.fixture(scope="module")
def prepared():
    m = make("sae")
    frames = road_frames(150, seed=4)
    return np.stack([m.preprocess(f) for f in frames]), frames


@pytest.mark.parametrize("kind", KINDS)
def test_fit_score_save_load_stream(kind, prepared, tmp_path):
    frames, raw = prepared
    m = make(kind, epochs=2, batch_size=32).fit(frames)
    if hasattr(m, "net_"):  # trained in the channels-last layout, kept in the default one
        assert all(p.is_contiguous() for p in m.net_.parameters())
    s = m.score(frames)
    assert s.shape == (len(frames),)
    finite = s[np.isfinite(s)]
    assert (finite > 0).all() and len(finite) >= len(frames) - m.context_frames
    if kind == "lstm":
        assert np.isnan(s[: m.context_frames]).all()
    path = tmp_path / f"{kind}.pt"
    m.save(path)
    torch.load(path, weights_only=True)  # loadable without executing code
    loaded = load_monitor(path)
    np.testing.assert_allclose(loaded.score(frames), s, rtol=1e-5, equal_nan=True)
    assert loaded.threshold(0.05) == pytest.approx(m.threshold(0.05))
    assert loaded.filter_k_ == m.filter_k_
    stream = loaded.stream()
    online = [stream.push(f) for f in raw[:8]]
    batch = loaded.score(frames[:8])
    for o, b in zip(online, batch, strict=True):
        if np.isnan(b):
            assert o is None
        else:
            assert o == pytest.approx(b, rel=1e-4)


def test_scoring_never_augments(prepared):
    frames, _ = prepared
    m = make("sae", epochs=1).fit(frames)
    np.testing.assert_array_equal(m.score(frames[:10]), m.score(frames[:10]))


def test_registry_and_errors(prepared):
    assert set(KINDS) <= set(kinds())
    with pytest.raises(UnknownIdError, match="did you mean 'sae'"):
        make("sea")
    with pytest.raises(NotFittedError):
        make("sae").score(prepared[0][:2])
    with pytest.raises(DataError):
        make("sae", calibration_split=1.5).fit(prepared[0])
    with pytest.raises(DataError):
        load_monitor("/nonexistent.pt")


def test_malicious_file_is_refused(tmp_path):
    import pickle

    class Evil:
        def __reduce__(self):
            return (print, ("pwned",))

    path = tmp_path / "evil.pt"
    path.write_bytes(pickle.dumps({"format": "selforacle-monitor", "x": Evil()}))
    with pytest.raises(DataError):
        load_monitor(path)


def test_calibration_split_and_filter_choice():
    groups = np.array([0] * 10 + [1] * 10)
    mask = calibration_mask(groups, 0.2)
    assert mask.sum() == 4 and mask[8:10].all() and mask[18:20].all()
    rng = np.random.default_rng(0)
    white = rng.random(500)
    smooth = np.convolve(rng.random(520), np.ones(8) / 8, mode="valid")[:500]
    assert choose_filter_k(white) == 1
    assert choose_filter_k(smooth) > 3


@pytest.mark.parametrize("kind", ["sae", "cae"])
def test_monitor_separates_corrupted_frames(kind):
    """Integration: trained on clean synthetic roads, errors on night and noise frames are far higher."""
    m = make(kind, epochs=6, batch_size=32, seed=0)
    train = road_frames(200, seed=10)
    test = road_frames(40, seed=11)
    m.fit(np.stack([m.preprocess(f) for f in train]))
    clean = m.score(np.stack([m.preprocess(f) for f in test]))
    theta = m.threshold(0.05)
    assert (clean >= theta).mean() <= 0.2
    for name in ("night", "noise"):
        bad = m.score(np.stack([m.preprocess(f) for f in CORRUPTIONS[name](test)]))
        labels = np.r_[np.zeros(len(clean)), np.ones(len(bad))]
        assert roc_auc_score(labels, np.r_[clean, bad]) >= 0.95, name
        assert (bad >= theta).mean() >= 0.8, name
    oracle = OnlineOracle(m, epsilon=0.05, healing_frames=5)
    states = [oracle.step(f).state for f in CORRUPTIONS["noise"](test[:10])]
    assert states.count("alarm") >= 5


def test_lstm_batch_scoring_matches_one_window_per_frame(prepared):
    """The LSTM's encode-once scoring equals scoring each k+1-frame window on its own, across runs and batches."""
    from selforacle.monitors.reconstructor import SCORE_BATCH, ReconstructorMonitor

    frames, _ = prepared
    m = make("lstm", epochs=1, batch_size=32).fit(frames)
    many = np.concatenate([frames, frames[::-1], frames])  # 450 frames: more than one scoring batch
    groups = np.repeat([0, 1, 2], [150, 3, 297])  # run 1 is shorter than the context: nothing scored there
    assert len(many) - 3 * m.context_frames > SCORE_BATCH
    fast = m._score(many, groups)
    slow = ReconstructorMonitor._score(m, many, groups)
    np.testing.assert_allclose(fast, slow, rtol=1e-4, atol=1e-7, equal_nan=True)
    assert np.isnan(fast[150:153]).all() and np.isfinite(fast[153 + m.context_frames:]).all()


def test_samples_per_epoch_bounds_each_epoch(prepared, monkeypatch):
    frames, _ = prepared
    m = make("sae", epochs=3, batch_size=10, samples_per_epoch=25)
    batches = []
    original = type(m).training_loss
    monkeypatch.setattr(type(m), "training_loss", lambda self, x: batches.append(len(x)) or original(self, x))
    m.fit(frames)
    assert batches == [10, 10, 5] * 3  # 25 samples per epoch, not the 120 training frames
    assert m.training_["samples_per_epoch"] == 25 and len(m.training_["loss_per_epoch"]) == 3
    assert m.get_params()["samples_per_epoch"] == 25
    with pytest.raises(DataError, match="samples_per_epoch"):
        make("sae", samples_per_epoch=0).fit(frames)


def test_files_record_provenance_and_info_shows_it(tmp_path):
    import torch as _torch

    from selforacle import __version__
    from selforacle.monitors import load_monitor as _load
    from selforacle.monitors import make as _make
    from selforacle.sim.synthetic import road_frames

    m = _make("sae", epochs=1, seed=7)
    frames = road_frames(20, seed=1)
    before = _torch.random.get_rng_state().clone()
    m.fit(np.stack([m.preprocess(f) for f in frames]))
    assert _torch.equal(before, _torch.random.get_rng_state())  # the fit seeds its own RNG, not the caller's
    m.save(tmp_path / "m.pt")
    made = _load(tmp_path / "m.pt").info()["provenance"]
    assert made["selforacle_version"] == __version__ and made["seed"] == 7


def test_registry_is_the_only_list_of_study_kinds():
    from selforacle.monitors.registry import display_name_of, study_kinds
    from selforacle.study import StudyConfig
    from selforacle.study.kinds import DEFAULT_DERIVED, WHITEBOX_KINDS

    plain = ("sae", "dae", "cae", "vae", "lstm", "deeproad", "sae-gradient", "sae-anisotropy")
    assert study_kinds() == (*plain, *WHITEBOX_KINDS)
    assert StudyConfig(out="x").monitors_or_default() == (*study_kinds(), *DEFAULT_DERIVED)
    assert StudyConfig(out="x", quick=True).monitors_or_default() == plain  # the quick study skips white-box kinds
    assert StudyConfig(out="x", monitors=("sae",)).monitors_or_default() == ("sae",)
    assert display_name_of(make("vae")) == "VAE"
