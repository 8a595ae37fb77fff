"""DeepRoad monitor: scores rise off the training distribution, real-weights loading, refusal, stride, round trip."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.decomposition import IncrementalPCA
from sklearn.metrics import roc_auc_score

from selforacle.errors import DataError, UnknownIdError
from selforacle.monitors import load_monitor, make
from selforacle.monitors.deeproad import StreamingPCA, parse_input_size
from selforacle.monitors.vgg import CONVS, VGG19Features, expected_shapes, feature_dim, load_vgg19_weights
from selforacle.sim.synthetic import CORRUPTIONS, road_frames

SMALL = {"input_size": "64x48", "pca_frames": 24, "pca_batch": 12, "batch_size": 8}


@pytest.fixture(scope="module")
def raw():
    return road_frames(80, seed=3)


@pytest.fixture(scope="module")
def fitted(raw):
    """Stand-in DeepRoad at the DeepRoad paper's 120x90 input, fitted on the first 60 frames."""
    m = make("deeproad", standin="random-vgg19", input_size="120x90", pca_frames=40, pca_batch=20, seed=1)
    prepared = np.stack([m.preprocess(f) for f in raw])
    m.fit(prepared[:60])
    return m, prepared


def torchvision_like_state(seed=0, extras=True):
    """Random tensors with the names and shapes of torchvision's vgg19().state_dict() (first layers + extras)."""
    gen = torch.Generator().manual_seed(seed)
    state = {name: torch.randn(shape, generator=gen) * 0.05 for name, shape in expected_shapes().items()}
    if extras:  # later layers and the classifier exist in a real file and must be ignored
        state["features.21.weight"] = torch.randn(512, 512, 3, 3, generator=gen)
        state["features.21.bias"] = torch.zeros(512)
        state["classifier.6.bias"] = torch.zeros(1000)
    return state


def test_score_rises_for_frames_unlike_training(fitted, raw):
    m, prepared = fitted
    nominal = m.score(prepared[60:])
    assert np.isfinite(nominal).all()
    for name, corrupt in CORRUPTIONS.items():
        shifted = m.score(np.stack([m.preprocess(f) for f in corrupt(raw[60:])]))
        assert np.median(shifted) > np.median(nominal), name
        if name in ("night", "fog"):
            labels = np.r_[np.zeros(len(nominal)), np.ones(len(shifted))]
            assert roc_auc_score(labels, np.r_[nominal, shifted]) > 0.9, name


def test_standin_is_labelled_everywhere(fitted):
    m, _ = fitted
    assert m.is_standin and "stand-in" in m.display_name.lower() and m.display_name != "DeepRoad"
    info = m.info()
    assert "STAND-IN" in info["kind"] and "STAND-IN" in info["label"] and info["standin"] is True
    assert "STAND-IN" in m.training_["features"] and m.training_["display_name"] == m.display_name


def test_refuses_without_weights_or_standin():
    frames = np.zeros((10, 48, 64, 3), dtype=np.uint8)
    with pytest.raises(DataError, match="--vgg-weights") as err:
        make("deeproad", **SMALL).fit(frames)
    assert "random-vgg19" in str(err.value) and "--deeproad-standin" in str(err.value)
    with pytest.raises(UnknownIdError, match="random-vgg19"):
        make("deeproad", standin="imagenet", **SMALL).fit(frames)
    make("deeproad", standin="random-vgg19").check_source()
    with pytest.raises(DataError, match="not both"):
        make("deeproad", standin="random-vgg19", vgg_weights="x.pt", **SMALL).fit(frames)


def test_real_weights_path(tmp_path, raw):
    state = torchvision_like_state()
    path = tmp_path / "vgg19.pth"
    torch.save(state, path)
    m = make("deeproad", vgg_weights=str(path), **SMALL)
    prepared = np.stack([m.preprocess(f) for f in raw[:40]])
    m.fit(prepared)
    assert m.display_name == "DeepRoad" and not m.is_standin
    assert m.info()["kind"] == "deeproad" and "user-supplied" in m.info()["label"]
    for i, _, _ in CONVS:
        torch.testing.assert_close(m.extractor_.features[i].weight, state[f"features.{i}.weight"])
    saved = tmp_path / "deeproad.pt"
    m.save(saved)
    path.unlink()  # the monitor file carries the weights it used
    loaded = load_monitor(saved)
    assert loaded.display_name == "DeepRoad"
    np.testing.assert_allclose(loaded.score(prepared), m.score(prepared), rtol=1e-5)


def test_weights_file_errors(tmp_path):
    with pytest.raises(DataError, match="not found"):
        load_vgg19_weights(tmp_path / "missing.pth")
    bad = torchvision_like_state(extras=False)
    bad["features.19.weight"] = torch.zeros(512, 256, 1, 1)
    del bad["features.0.bias"]
    torch.save(bad, tmp_path / "bad.pth")
    with pytest.raises(DataError, match=r"missing features\.0\.bias.*wrong shape features\.19\.weight"):
        load_vgg19_weights(tmp_path / "bad.pth")
    (tmp_path / "junk.pth").write_bytes(b"not a state dict")
    with pytest.raises(DataError, match="not a loadable state dict"):
        load_vgg19_weights(tmp_path / "junk.pth")


def test_features_match_torchvision_layout():
    """Content = ReLU(block3_conv2), style = Gram of ReLU(block4_conv1) / positions, ImageNet-normalised RGB."""
    state = torchvision_like_state(extras=False)
    net = VGG19Features()
    net.features.load_state_dict({k.removeprefix("features."): v for k, v in state.items()})
    frames = torch.randint(0, 256, (2, 40, 36, 3), dtype=torch.uint8)
    x = frames.permute(0, 3, 1, 2).float() / 255
    x = (x - torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)) / torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)

    def conv(t, i):
        return F.relu(F.conv2d(t, state[f"features.{i}.weight"], state[f"features.{i}.bias"], padding=1))

    x = F.max_pool2d(conv(conv(x, 0), 2), 2)
    x = F.max_pool2d(conv(conv(x, 5), 7), 2)
    content = conv(conv(x, 10), 12)
    x = F.max_pool2d(conv(conv(content, 14), 16), 2)
    style = conv(x, 19).flatten(2)
    gram = style @ style.transpose(1, 2) / style.shape[2]
    expected = torch.cat([content.flatten(1), gram.flatten(1)], dim=1)
    got = net(frames)
    assert got.shape == (2, feature_dim(40, 36))
    torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-4)


def test_stride_scores_every_nth_frame_and_filter_covers_gaps(raw, tmp_path):
    m = make("deeproad", standin="random-vgg19", score_stride=3, **SMALL)
    prepared = np.stack([m.preprocess(f) for f in raw[:40]])
    m.fit(prepared)
    assert m.filter_k_ >= 3
    groups = np.r_[np.zeros(7, dtype=int), np.ones(5, dtype=int)]
    s = m.score(prepared[:12], groups)
    assert np.flatnonzero(np.isfinite(s)).tolist() == [0, 3, 6, 7, 10]
    path = tmp_path / "strided.pt"
    m.save(path)
    torch.load(path, weights_only=True)
    loaded = load_monitor(path)
    np.testing.assert_allclose(loaded.score(prepared[:12], groups), s, rtol=1e-5, equal_nan=True)
    assert loaded.filter_k_ == m.filter_k_ and loaded.threshold(0.05) == pytest.approx(m.threshold(0.05))
    assert loaded.stream().push(raw[0]) == pytest.approx(s[0], rel=1e-4)  # online: every pushed frame scored


def test_score_selected_on_the_masked_frames_equals_strided_score(raw):
    m = make("deeproad", standin="random-vgg19", score_stride=4, **SMALL)
    prepared = np.stack([m.preprocess(f) for f in raw[:30]])
    m.fit(prepared)
    groups = np.zeros(30, dtype=np.int64)
    mask = m.score_mask(groups)
    assert np.flatnonzero(mask).tolist() == list(range(0, 30, 4))
    np.testing.assert_allclose(m.score_selected(prepared[mask]), m.score(prepared, groups)[mask], rtol=1e-6)


def test_streaming_pca_matches_sklearn_incremental_pca():
    rng = np.random.default_rng(0)
    latent = rng.normal(size=(90, 4)) * np.array([8.0, 5.0, 3.0, 0.5])
    x = (latent @ rng.normal(size=(4, 3000)) + rng.normal(size=(90, 3000)) * 0.2 + 3).astype(np.float32)
    mine, ref = StreamingPCA(3), IncrementalPCA(3)
    for chunk in np.array_split(np.arange(90), 3):
        mine.partial_fit(x[chunk])
        ref.partial_fit(x[chunk])
    cos = np.abs((mine.components_.numpy().astype(np.float64) * ref.components_).sum(axis=1))
    np.testing.assert_allclose(cos, 1.0, atol=1e-6)
    np.testing.assert_allclose(mine.mean_.numpy(), ref.mean_, atol=1e-4)
    np.testing.assert_allclose(mine.explained_variance_ratio_, ref.explained_variance_ratio_, rtol=1e-4)


@settings(max_examples=30, deadline=None)
@given(st.integers(32, 400), st.integers(32, 400), st.booleans())
def test_input_size_parsing(w, h, square):
    if square:
        assert parse_input_size(str(w)) == (w, w)
    else:
        assert parse_input_size(f"{w}x{h}") == (h, w)


def test_bad_params():
    frames = np.zeros((10, 48, 64, 3), dtype=np.uint8)
    unchecked = make("deeproad", standin="random-vgg19", input_size="big")  # constructors only store (sklearn)
    assert unchecked.input_size == "big"
    with pytest.raises(DataError, match="input_size"):
        unchecked.fit(frames)
    for bad in ({"score_stride": 0}, {"pca_frames": 2}, {"k_neighbours": 0}, {"pca_batch": 4}):
        with pytest.raises(DataError):
            make("deeproad", standin="random-vgg19", **{**SMALL, **bad}).fit(frames)


def test_score_is_mean_distance_to_k_nearest_training_points(fitted):
    m, prepared = fitted
    assert m.k_ == 40 // 6 and m.points_.shape == (40, 3)
    points = m._project(prepared[60:66])
    dist = np.sqrt(((points[:, None, :] - m.points_[None]) ** 2).sum(axis=2))
    expected = np.sort(dist, axis=1)[:, : m.k_].mean(axis=1)
    np.testing.assert_allclose(m.score(prepared[60:66]), expected, rtol=1e-6)


def test_display_name_of_any_monitor(fitted):
    from selforacle.monitors.registry import display_name_of

    assert display_name_of(make("sae")) == "SAE"
    assert display_name_of(fitted[0]) == fitted[0].display_name != "DeepRoad"


def test_study_params():
    from selforacle.monitors.deeproad import QUICK_PARAMS, STUDY_PARAMS, study_params

    assert study_params() is None
    assert study_params(standin="random-vgg19") == {**STUDY_PARAMS, "vgg_weights": None, "standin": "random-vgg19"}
    p = study_params("w.pth", "random-vgg19", quick=True, seed=3)
    assert p == {**QUICK_PARAMS, "vgg_weights": "w.pth", "standin": None, "seed": 3}
    assert make("deeproad", **p).display_name == "DeepRoad"
