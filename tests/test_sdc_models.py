"""Driving models, their files, training and the agent API (synthetic data; no simulator needed)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from selforacle.data.recordings import RecordingWriter
from selforacle.errors import DataError, UnknownIdError
from selforacle.sdc.agent import Agent, load_agent, throttle_rule
from selforacle.sdc.model_input import DrivingPreprocessing
from selforacle.sdc.models import MODELS, build_model, count_parameters
from selforacle.sdc.training import (
    TrainingConfig,
    balance_weights,
    load_driving_data,
    train_and_save,
    train_model,
)
from selforacle.sdc.weights import default_weights_path, load_model, read_model_file, save_model


def stripe_frame(steering: float) -> np.ndarray:
    """A 160x320 frame whose bright band's column encodes the steering (a learnable toy task)."""
    img = np.full((160, 320, 3), 60, dtype=np.uint8)
    centre = int(160 + 110 * steering)
    img[60:135, max(0, centre - 12): centre + 12] = (230, 230, 230)
    return img


@pytest.fixture(scope="module")
def stripe_recording(tmp_path_factory: pytest.TempPathFactory):
    root = tmp_path_factory.mktemp("rec") / "stripes"
    with RecordingWriter(root, ("frame",)) as writer:
        for i in range(120):
            s = 0.8 * math.sin(i / 8.0)
            writer.write(stripe_frame(s), steering=s, throttle=0.5, brake=0.0, speed=20.0, frame=i)
    return root


@pytest.mark.parametrize("name", list(MODELS))
def test_models_map_yuv_crops_to_one_steering_per_frame(name: str) -> None:
    model = build_model(name).eval()
    x = torch.rand(3, 3, 66, 200) * 255
    with torch.inference_mode():
        assert model(x).shape == (3,)
    # Epoch's reduced dense layer keeps the file under 10 MB (float32)
    assert count_parameters(model) * 4 < 10 * 2**20


def test_chauffeur_predicts_every_step_of_a_sequence() -> None:
    model = build_model("chauffeur", sequence_length=4).eval()
    with torch.inference_mode():
        out = model(torch.rand(2, 4, 3, 66, 200) * 255)
    assert out.shape == (2, 4)


def test_preprocessing_crops_resizes_and_converts_to_yuv() -> None:
    prep = DrivingPreprocessing()
    frame = np.zeros((160, 320, 3), dtype=np.uint8)
    frame[..., 0] = 255  # pure red: YUV has V well above 128
    out = prep(frame)
    assert out.shape == (66, 200, 3) and out.dtype == np.uint8
    assert out[..., 2].mean() > 200 and abs(int(out[..., 0].mean()) - 76) <= 2
    with pytest.raises(DataError):
        prep(np.zeros((80, 320, 3), dtype=np.uint8))


def test_model_file_round_trip_loads_with_weights_only(tmp_path) -> None:
    model = build_model("epoch")
    path = save_model(tmp_path / "m.pt", "epoch", model, preprocessing=DrivingPreprocessing(),
                      training={"seconds": 1.5})
    raw = torch.load(path, weights_only=True)
    assert raw["model"] == "epoch" and raw["training"]["seconds"] == 1.5
    loaded, prep, meta = load_model(path)
    assert prep == DrivingPreprocessing() and meta["params"]["dense_units"] == 1024
    for a, b in zip(model.state_dict().values(), loaded.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    assert not list(tmp_path.glob("*.tmp"))


def test_foreign_or_missing_model_files_are_data_errors(tmp_path) -> None:
    with pytest.raises(DataError, match="not found"):
        read_model_file(tmp_path / "none.pt")
    torch.save({"hello": 1}, tmp_path / "foreign.pt")
    with pytest.raises(DataError, match="not a SelfOracle"):
        read_model_file(tmp_path / "foreign.pt")


def test_loading_uses_centre_and_available_side_cameras(stripe_recording) -> None:
    data = load_driving_data([stripe_recording], DrivingPreprocessing(), side_cameras=True)
    assert data.images.shape == (120, 66, 200, 3)  # the recording has no side images
    assert set(np.unique(data.camera)) == {0}
    half = load_driving_data([stripe_recording], DrivingPreprocessing(), subsample=2)
    assert len(half.steering) == 60 and np.array_equal(half.position, np.arange(60))


@pytest.mark.parametrize("name,params", [("dave2", {}), ("chauffeur", {"sequence_length": 3})])
def test_training_loss_falls(stripe_recording, name: str, params: dict) -> None:
    data = load_driving_data([stripe_recording], DrivingPreprocessing())
    cfg = TrainingConfig(epochs=4, batch_size=16, learning_rate=1e-3, augment_p=0.0, patience=10, progress=False,
                         seed=1, threads=1, samples_per_epoch=64)
    model, summary = train_model(name, data, cfg, **params)
    losses = [h["train_loss"] for h in summary["history"]]
    assert len(losses) == 4
    assert losses[-1] < 0.6 * losses[0]
    assert summary["val_samples"] > 0 and math.isfinite(summary["best_val_loss"])
    # trained in the channels-last layout (runtimes.channels_last), returned in the default one
    assert all(p.is_contiguous() for p in model.parameters())


def test_training_is_seeded(stripe_recording) -> None:
    data = load_driving_data([stripe_recording], DrivingPreprocessing())
    cfg = TrainingConfig(epochs=1, batch_size=16, progress=False, seed=3, threads=1, samples_per_epoch=32)
    a, _ = train_model("dave2", data, cfg)
    b, _ = train_model("dave2", data, cfg)
    for x, y in zip(a.state_dict().values(), b.state_dict().values(), strict=True):
        assert torch.equal(x, y)


def test_trained_file_drives_as_an_agent(stripe_recording, tmp_path) -> None:
    out = tmp_path / "chauffeur.pt"
    cfg = TrainingConfig(epochs=1, batch_size=8, progress=False, threads=1, samples_per_epoch=8)
    summary = train_and_save("chauffeur", [stripe_recording], out, cfg, sequence_length=3)
    assert summary["epochs_run"] == 1
    agent = load_agent(str(out), speed_limit=25.0)
    assert isinstance(agent, Agent) and agent.name == "chauffeur" and agent.speed_limit == 25.0
    for _ in range(5):
        steering, throttle = agent(stripe_frame(0.3), {"speed": 10.0})
        assert -1.0 <= steering <= 1.0
        assert throttle == pytest.approx(throttle_rule(steering, 10.0, 25.0))
    assert len(agent._history) == 3
    agent.reset()
    assert len(agent._history) == 0


def test_load_agent_errors(tmp_path) -> None:
    with pytest.raises(UnknownIdError, match="did you mean 'dave2'"):
        load_agent("dave3")
    with pytest.raises(DataError, match="not found"):
        load_agent(str(tmp_path / "missing.pt"))


@pytest.mark.parametrize("name", list(MODELS))
def test_default_weights_are_shipped_small_and_safe(name: str) -> None:
    path = default_weights_path(name)
    assert path.is_file(), f"default weights missing: {path}"
    assert path.stat().st_size < 10 * 2**20
    payload = torch.load(path, weights_only=True)
    assert payload["model"] == name and payload["training"]["seconds"] > 0
    agent = load_agent(name)
    steering, throttle = agent(np.zeros((160, 320, 3), dtype=np.uint8), {"speed": 0.0})
    assert -1.0 <= steering <= 1.0 and -1.0 <= throttle <= 1.0


def test_balance_weights_favour_rare_steering() -> None:
    targets = np.array([0.0] * 99 + [0.5])
    w = balance_weights(targets, 0.05)
    assert w.mean() == pytest.approx(1.0) and w[-1] == pytest.approx(w[0] * np.sqrt(99))


@given(st.floats(-1, 1), st.floats(0, 60), st.floats(1, 60))
def test_throttle_rule(steering: float, speed: float, limit: float) -> None:
    value = throttle_rule(steering, speed, limit)
    assert -1.0 <= value <= 1.0
    assert value == pytest.approx(min(1.0, max(-1.0, 1 - steering**2 - (speed / limit) ** 2)))
