"""selforacle.Monitor, the detector API: raw frames of any size in, errors and filtered alarms out."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import selforacle
from selforacle.errors import DataError
from selforacle.filters import causal_mean
from selforacle.sim.synthetic import darken, road_frames

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def fitted():
    frames = road_frames(80, height=120, width=240, seed=3)  # not the camera's 160x320: resized inside
    return selforacle.Monitor("sae", epochs=3, seed=0).fit(frames), frames


def test_fit_returns_self_and_scores_raw_frames(fitted):
    monitor, frames = fitted
    errors = monitor.decision_function(frames[:20])
    assert errors.shape == (20,) and np.isfinite(errors).all()
    assert np.allclose(errors, monitor.monitor_.score(monitor.prepare(frames[:20])))
    dark = monitor.decision_function(darken(frames[:20]))
    assert np.median(dark) > np.median(errors)


def test_predict_is_the_filtered_error_above_theta(fitted):
    monitor, frames = fitted
    test = np.concatenate([frames[:30], darken(frames[30:60])])
    alarms = monitor.predict(test, epsilon=0.05)
    expected = causal_mean(monitor.decision_function(test), monitor.filter_k_) > monitor.threshold(0.05)
    assert alarms.dtype == bool and np.array_equal(alarms, expected)
    assert alarms[-10:].all() and alarms.sum() < len(test)
    groups = np.repeat([0, 1], 30)
    per_run = monitor.predict(test, groups=groups)
    second = causal_mean(monitor.decision_function(test[30:]), monitor.filter_k_) > monitor.threshold()
    assert np.array_equal(per_run[30:], second)


def test_threshold_follows_epsilon(fitted):
    monitor, _ = fitted
    assert monitor.threshold(0.01) > monitor.threshold(0.05) > monitor.threshold(0.1)
    assert monitor.threshold() == monitor.monitor_.threshold(monitor.epsilon)


def test_get_and_set_params():
    m = selforacle.Monitor("dae", epochs=2, batch_size=16)
    params = m.get_params()
    assert params["kind"] == "dae" and params["epochs"] == 2 and params["batch_size"] == 16
    assert params["device"] == "cpu" and params["epsilon"] == 0.05
    assert m.set_params(epochs=4, epsilon=0.01) is m
    assert m.get_params()["epochs"] == 4 and m.epsilon == 0.01 and m.monitor_.epochs == 4
    m.set_params(kind="sae")
    assert m.monitor_.kind == "sae" and m.get_params()["epochs"] == 4
    with pytest.raises(DataError, match="unknown parameter"):
        m.set_params(no_such_thing=1)


def test_save_and_load_round_trip(fitted, tmp_path):
    monitor, frames = fitted
    monitor.save(tmp_path / "m.pt")
    again = selforacle.Monitor.load(tmp_path / "m.pt")
    assert np.allclose(again.decision_function(frames[:5]), monitor.decision_function(frames[:5]))
    assert again.thresholds_ == monitor.thresholds_


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the error where no GPU is visible")
def test_cuda_without_gpu_is_a_clear_error():
    with pytest.raises(DataError, match="sees no CUDA GPU"):
        selforacle.Monitor("sae", device="cuda")
    assert selforacle.Monitor("sae", device="auto").device_.type == "cpu"
    with pytest.raises(DataError, match="unknown device"):
        selforacle.Monitor("sae", device="tpu-ish")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")
def test_cuda_gives_the_cpu_errors():
    frames = road_frames(40, seed=5)
    cpu = selforacle.Monitor("sae", epochs=2, seed=0).fit(frames)
    gpu = selforacle.Monitor("sae", epochs=2, seed=0, device="cuda").fit(frames)
    assert next(gpu.monitor_.net_.parameters()).is_cuda
    assert np.allclose(cpu.decision_function(frames), gpu.decision_function(frames), rtol=1e-2)


def test_bad_frames_are_data_errors(fitted):
    monitor, _ = fitted
    with pytest.raises(DataError, match="RGB uint8"):
        monitor.decision_function(np.zeros((2, 160, 320), dtype=np.uint8))
    with pytest.raises(DataError, match="no frames"):
        monitor.decision_function([])


def test_import_selforacle_stays_light():
    code = "import sys, selforacle; assert 'torch' not in sys.modules; print(selforacle.Monitor.__name__)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "Monitor"


@pytest.mark.slow
def test_quickstart_example_runs(tmp_path):
    png = tmp_path / "timeline.png"
    out = subprocess.run([sys.executable, str(ROOT / "examples" / "detector_quickstart.py"), "", str(png)],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "alarms" in out.stdout
