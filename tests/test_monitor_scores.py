"""Score options of the reconstructors: contrast loss, two-sided tails, latent density, files, options."""

import json

import numpy as np
import pytest
import torch
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats
from sklearn.metrics import roc_auc_score

from selforacle.cli import main
from selforacle.errors import DataError
from selforacle.monitors import load_monitor, make
from selforacle.monitors.reconstructor import to_tensor
from selforacle.monitors.scores import (
    MEASURES,
    LatentDensity,
    ScoreFunction,
    parse_score,
    per_frame_blockiness,
    per_frame_gradient_anisotropy,
    per_frame_gradient_error,
    per_frame_horizontal_gradient_error,
    per_frame_intensity,
    per_frame_ssim_error,
    per_frame_vertical_gradient_error,
    tail_surprise,
)
from selforacle.sim.synthetic import rain, road_frames
from selforacle.threshold import GammaFit


@pytest.fixture(scope="module")
def data():
    m = make("sae")
    train = road_frames(160, seed=21)
    test = road_frames(40, seed=22)
    prep = lambda frames: np.stack([m.preprocess(f) for f in frames])  # noqa: E731
    return prep(train), prep(test)


@pytest.fixture(scope="module")
def sae(data):
    return make("sae", epochs=4, batch_size=32, seed=0).fit(data[0])


def towards_mean(frames: np.ndarray, mean: np.ndarray, strength: float = 0.6) -> np.ndarray:
    """Contrast loss that keeps the brightness: blend each frame towards the mean training frame."""
    return np.clip(frames * (1 - strength) + mean * strength, 0, 255).astype(np.uint8)


def auc(clean, bad):
    return roc_auc_score(np.r_[np.zeros(len(clean)), np.ones(len(bad))], np.r_[clean, bad])


def test_scores_rise_with_contrast_loss_where_the_pixel_error_falls(data, sae):
    train, test = data
    low_contrast = towards_mean(test, train.mean(axis=0))
    plain_clean, plain_bad = sae.score(test), sae.score(low_contrast)
    assert np.median(plain_bad) < np.median(plain_clean)  # the pixel error's blind spot: an easier frame
    for scoring, tails in [("mse", "both"), ("mahalanobis", "upper"), ("mse+mahalanobis", "upper")]:
        m = make("sae", epochs=4, batch_size=32, seed=0, scoring=scoring, tails=tails).fit(train, pretrained=sae)
        assert auc(m.score(test), m.score(low_contrast)) >= 0.9, (scoring, tails)


def test_structural_errors_rise_when_contrast_is_lowered_against_the_original():
    x = to_tensor(road_frames(4, seed=3)[:, ::2, ::2])
    grey = 0.5 * x + 0.5 * 0.78
    assert (per_frame_ssim_error(x, x) < 1e-3).all()
    assert (per_frame_ssim_error(grey, x) > 0.05).all()
    assert (per_frame_gradient_error(x, x) == 0).all()
    assert (per_frame_gradient_error(grey, x) > per_frame_gradient_error(x * 0.98 + 0.01, x)).all()


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), h=st.integers(2, 9), w=st.integers(2, 9))
def test_gradient_error_is_its_vertical_plus_its_horizontal_part(seed, h, w):
    gen = torch.Generator().manual_seed(seed)
    x, y = torch.rand(3, 3, h, w, generator=gen), torch.rand(3, 3, h, w, generator=gen)
    v, hz = per_frame_vertical_gradient_error(x, y), per_frame_horizontal_gradient_error(x, y)
    torch.testing.assert_close(per_frame_gradient_error(x, y), v + hz)
    torch.testing.assert_close(per_frame_gradient_anisotropy(x, y), hz.clamp_min(1e-12) / v.clamp_min(1e-12))
    assert (per_frame_gradient_anisotropy(x, y) > 0).all()


def test_a_vertical_smear_lowers_the_vertical_gradient_error_most():
    x = to_tensor(road_frames(4, seed=3)[:, ::2, ::2])
    smeared = (x + torch.roll(x, 1, dims=2) + torch.roll(x, -1, dims=2)) / 3  # blur along the height only
    flat = torch.full_like(x, 0.5)  # a reconstruction without detail
    v_drop = per_frame_vertical_gradient_error(smeared, flat) / per_frame_vertical_gradient_error(x, flat)
    h_drop = per_frame_horizontal_gradient_error(smeared, flat) / per_frame_horizontal_gradient_error(x, flat)
    assert (v_drop < 1).all() and (v_drop < 0.8 * h_drop).all()
    assert (per_frame_gradient_anisotropy(smeared, flat) > 1.2 * per_frame_gradient_anisotropy(x, flat)).all()


def test_sae_anisotropy_is_registered_with_its_options_and_sees_rain(sae):
    m = make("sae", epochs=4, batch_size=32, seed=0)
    raw_test = road_frames(40, seed=22)
    prep = lambda frames: np.stack([m.preprocess(f) for f in frames])  # noqa: E731
    clean, wet = prep(raw_test), prep(rain(raw_test, 0.5))
    train = prep(road_frames(160, seed=21))
    split = make("sae-anisotropy", epochs=4, batch_size=32, seed=0).fit(train, pretrained=sae)
    assert split.scoring == "hgradient+anisotropy" and split.tails == "both"
    assert auc(split.score(clean), split.score(wet)) >= 0.95


@settings(max_examples=50, deadline=None)
@given(q=st.floats(1e-6, 0.5 - 1e-6), shape=st.floats(0.5, 50), scale=st.floats(1e-4, 10))
def test_two_sided_surprise_puts_epsilon_half_in_each_tail(q, shape, scale):
    fit = GammaFit(shape, scale, 100, 0.0, 1.0)
    lo, hi = stats.gamma.ppf([q, 1 - q], shape, scale=scale)
    s = tail_surprise(np.array([lo, hi]), fit, "both")
    # a value at the q or 1-q quantile has two-sided tail probability 2q: surprise -log(2q) at both ends
    np.testing.assert_allclose(s, -np.log(2 * q), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(tail_surprise(np.array([hi]), fit, "upper"), -np.log(q), rtol=1e-5, atol=1e-6)


def test_two_sided_alarm_rate_matches_epsilon_on_nominal_values():
    rng = np.random.default_rng(0)
    fit = GammaFit(20.0, 0.01, 100, 0.0, 1.0)
    values = rng.gamma(20.0, 0.01, 200_000)
    s = tail_surprise(values, fit, "both")
    for eps in (0.1, 0.05, 0.01):
        low, high = values <= stats.gamma.ppf(eps / 2, 20, scale=0.01), values >= stats.gamma.isf(eps / 2, 20, scale=0.01)
        alarms = s >= -np.log(eps)
        assert abs(alarms.mean() - eps) < 0.003
        assert alarms[low].all() and alarms[high].all()


@settings(max_examples=30, deadline=None)
@given(st.lists(st.sampled_from(MEASURES), min_size=1, max_size=4, unique=True))
def test_score_names_parse_and_round_trip(parts):
    assert parse_score("+".join(parts)) == tuple(parts)


@pytest.mark.parametrize("bad", ["", "psnr", "mse+", "mse+mse", "MSE"])
def test_unknown_scores_and_tails_are_refused(bad):
    with pytest.raises(DataError):
        make("sae", scoring=bad)
    with pytest.raises(DataError, match="tails"):
        make("vae", tails="left")


def test_latent_density_is_larger_away_from_the_codes_and_round_trips():
    rng = np.random.default_rng(1)
    codes = rng.normal(size=(400, 8)) * np.arange(1, 9)
    d = LatentDensity.fit(codes)
    near, far = d.distance(codes[:50]), d.distance(codes[:50] + 5.0)
    assert (far > near).mean() > 0.9
    back = LatentDensity.from_state(d.to_state())
    np.testing.assert_allclose(back.distance(codes[:5]), d.distance(codes[:5]))


@pytest.mark.parametrize("kind,scoring,tails", [("sae", "mahalanobis", "upper"), ("vae", "mse+ssim", "both"),
                                                ("lstm", "gradient+mahalanobis", "both"), ("cae", "ssim", "upper")])
def test_options_are_stored_and_files_round_trip(kind, scoring, tails, data, tmp_path):
    train, test = data
    m = make(kind, epochs=1, batch_size=32, scoring=scoring, tails=tails).fit(train[:100])
    s = m.score(test)
    path = tmp_path / f"{kind}.pt"
    m.save(path)
    torch.load(path, weights_only=True)
    loaded = load_monitor(path)
    assert (loaded.scoring, loaded.tails) == (scoring, tails)
    np.testing.assert_allclose(loaded.score(test), s, rtol=1e-5, equal_nan=True)
    assert loaded.threshold(0.05) == pytest.approx(m.threshold(0.05))
    assert scoring in loaded.display_name and loaded.display_name.startswith(kind.upper())
    finite = s[np.isfinite(s)]
    assert (finite > 0).all() and len(finite) >= len(test) - m.context_frames


def test_online_stream_matches_batch_scores_for_an_option(data):
    train, _ = data
    raw = road_frames(10, seed=22)
    m = make("lstm", epochs=1, batch_size=32, scoring="mse+mahalanobis").fit(train[:100])
    batch = m.score(np.stack([m.preprocess(f) for f in raw]))
    stream = m.stream()
    online = [stream.push(f) for f in raw]
    assert online[:m.context_frames] == [None] * m.context_frames
    np.testing.assert_allclose(online[m.context_frames:], batch[m.context_frames:], rtol=1e-4)


def test_files_without_score_options_load_with_the_plain_error(data, sae, tmp_path):
    train, test = data
    path = tmp_path / "old.pt"
    sae.save(path)
    payload = torch.load(path, weights_only=True)
    for key in ("scoring", "tails"):
        del payload["params"][key]
    del payload["state"]["score"]
    torch.save(payload, path)
    old = load_monitor(path)
    assert old.scoring == "mse" and old.display_name == "SAE"
    np.testing.assert_allclose(old.score(test), sae.score(test), rtol=1e-6)


def test_pretrained_network_is_reused_only_for_the_same_kind(data, sae):
    train, test = data
    plain = make("sae", epochs=4, batch_size=32, seed=0).fit(train, pretrained=sae)
    np.testing.assert_allclose(plain.score(test), sae.score(test), rtol=1e-6)
    assert plain.threshold(0.05) == pytest.approx(sae.threshold(0.05))
    with pytest.raises(DataError, match="adopt"):
        make("dae", epochs=1).fit(train, pretrained=sae)


def test_score_function_raw_and_combined():
    assert ScoreFunction("mse").is_raw and not ScoreFunction("mse", "both").is_raw
    assert not ScoreFunction("mse+ssim").is_raw and ScoreFunction("mahalanobis").needs_latent


def test_cli_score_options(nominal_recording, tmp_path):
    runner = CliRunner()
    out = tmp_path / "m.pt"
    r = runner.invoke(main, ["monitor", "train", "--kind", "sae", "--data", str(nominal_recording), "--out", str(out),
                             "--epochs", "1", "--score", "mse+mahalanobis", "--tails", "both"])
    assert r.exit_code == 0, r.output
    info = json.loads(runner.invoke(main, ["monitor", "info", str(out), "--json"]).output)
    assert info["params"]["scoring"] == "mse+mahalanobis" and info["params"]["tails"] == "both"
    bad = tmp_path / "bad.pt"
    r = runner.invoke(main, ["monitor", "train", "--kind", "sae", "--data", str(nominal_recording), "--out", str(bad),
                             "--score", "psnr"])
    assert r.exit_code == 2 and "unknown score 'psnr'" in r.output and len(r.output.strip().splitlines()) == 1
    r = runner.invoke(main, ["monitor", "train", "--kind", "deeproad", "--data", str(nominal_recording),
                             "--out", str(bad), "--score", "ssim", "--deeproad-standin", "random-vgg19"])
    assert r.exit_code == 2 and "--score does not apply to --kind deeproad (its own options: --vgg-weights" in r.output
    assert not bad.exists()


def test_registered_option_kind_for_the_study():
    m = make("vae-mahalanobis")
    assert (m.kind, m.scoring, m.tails) == ("vae", "mse+mahalanobis", "upper")
    assert m.display_name == "VAE-mse+mahalanobis"
    assert make("vae-mahalanobis", scoring="ssim").scoring == "ssim"


def test_readme_recommended_line_is_one_command_that_builds_the_kind_sae_camera():
    import re
    import shlex
    from pathlib import Path

    readme = (Path(__file__).parents[1] / "README.md").read_text()
    section = readme.split("## Recommended monitor", 1)[1]
    block = re.search(r"```bash\n(.*?)```", section, re.S).group(1).strip().splitlines()
    assert len(block) == 1
    words = shlex.split(block[0])
    assert words[:3] == ["selforacle", "monitor", "train"] and words[-4:] == ["--data", "DIR", "--out", "FILE"]
    option = dict(zip(words[3:-4:2], words[4:-4:2], strict=True))
    built = make(option["--kind"], scoring=option["--score"], tails=option["--tails"],
                 threshold_method=option["--threshold-method"])
    kind = make("sae-camera")
    assert (built.kind, built.scoring, built.tails, built.threshold_method) == (
        kind.kind, kind.scoring, kind.tails, kind.threshold_method)


def jpeg(frame: np.ndarray, quality: int) -> np.ndarray:
    """A camera frame compressed as JPEG at `quality` and decoded again (Pillow)."""
    import io

    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(frame).save(buffer, format="JPEG", quality=quality)
    return np.asarray(Image.open(io.BytesIO(buffer.getvalue())).convert("RGB"))


def test_blockiness_sees_hard_jpeg_compression_of_a_camera_frame_and_nothing_else_moves_it_much():
    m = make("sae")
    frames = road_frames(12, seed=5)

    def blockiness(fs):
        x = to_tensor(np.stack([m.preprocess(f) for f in fs]))
        return per_frame_blockiness(x, x).numpy()

    clean, hard = blockiness(frames), blockiness([jpeg(f, 10) for f in frames])
    assert auc(clean, hard) == 1.0
    assert hard.mean() > clean.mean() + 0.1
    brighter = blockiness([np.clip(f.astype(int) + 40, 0, 255).astype(np.uint8) for f in frames])
    assert np.abs(brighter - clean).max() < 0.1


def test_intensity_follows_a_brightness_shift_either_way_and_ignores_the_reconstruction():
    m = make("sae")
    frames = road_frames(8, seed=6)

    def intensity(fs, other=None):
        x = to_tensor(np.stack([m.preprocess(f) for f in fs]))
        return per_frame_intensity(x, other if other is not None else x).numpy()

    clean = intensity(frames)
    brighter = intensity([np.clip(f.astype(int) + 30, 0, 255).astype(np.uint8) for f in frames])
    darker = intensity([(f * 0.5).astype(np.uint8) for f in frames])
    assert (brighter > clean).all() and (darker < clean).all()
    assert np.array_equal(intensity(frames, torch.zeros(8, 3, 80, 160)), clean)
