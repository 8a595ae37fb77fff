"""`selforacle monitor export`: TorchScript and ONNX graphs give the monitor's errors and carry its thresholds."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from selforacle.cli import main
from selforacle.monitors import make
from selforacle.monitors.export import EXTRA_FILE, OnnxErrors, read_export_metadata
from selforacle.monitors.reconstructor import to_tensor
from selforacle.sim.synthetic import road_frames


@pytest.fixture(scope="module")
def monitor_file(tmp_path_factory):
    m = make("sae", hidden=8, epochs=1)
    frames = np.stack([m.preprocess(f) for f in road_frames(40, seed=6)])
    m.fit(frames)
    path = tmp_path_factory.mktemp("export") / "sae.pt"
    m.save(path)
    return path, m, frames


def check_metadata(meta, m):
    assert meta["kind"] == "sae" and meta["filter_k"] == m.filter_k_
    assert {float(e): t for e, t in meta["thresholds"].items()} == pytest.approx(m.thresholds_)
    assert meta["input"]["shape"] == ["N", 3, m.height, m.width]
    assert meta["preprocessing"] == m.preprocessing.to_dict()


def test_torchscript_export(monitor_file, tmp_path):
    path, m, frames = monitor_file
    out = tmp_path / "sae.ts"
    result = CliRunner().invoke(main, ["monitor", "export", "--monitor", str(path), "--format", "torchscript",
                                       "--out", str(out)])
    assert result.exit_code == 0, result.output
    extra = {EXTRA_FILE: ""}
    graph = torch.jit.load(str(out), _extra_files=extra)
    check_metadata(json.loads(extra[EXTRA_FILE]), m)
    check_metadata(read_export_metadata(out), m)
    with torch.inference_mode():
        errors = graph(to_tensor(frames[:7])).double().numpy()
    assert np.allclose(errors, m.score(frames[:7]), rtol=1e-5)


def test_onnx_export(monitor_file, tmp_path):
    pytest.importorskip("onnx")
    pytest.importorskip("onnxruntime")
    path, m, frames = monitor_file
    out = tmp_path / "sae.onnx"
    result = CliRunner().invoke(main, ["monitor", "export", "--monitor", str(path), "--format", "onnx",
                                       "--out", str(out)])
    assert result.exit_code == 0, result.output
    scorer = OnnxErrors(out)
    check_metadata(scorer.metadata, m)
    assert np.allclose(scorer(frames[:5]), m.score(frames[:5]), rtol=1e-4)
    assert scorer(frames[:1]).shape == (1,)  # dynamic batch axis


def test_export_refuses_sequence_models_and_own_input(tmp_path, monitor_file):
    path, _, _ = monitor_file
    lstm = make("lstm", epochs=1)
    frames = np.stack([lstm.preprocess(f) for f in road_frames(30, seed=7)])
    lstm.fit(frames)
    lstm.save(tmp_path / "lstm.pt")
    result = CliRunner().invoke(main, ["monitor", "export", "--monitor", str(tmp_path / "lstm.pt"), "--format",
                                       "torchscript", "--out", str(tmp_path / "l.ts")])
    assert result.exit_code == 2 and "cannot be exported" in result.output
    result = CliRunner().invoke(main, ["monitor", "export", "--monitor", str(path), "--format", "onnx",
                                       "--out", str(path)])
    assert result.exit_code == 2 and "must differ" in result.output
    result = CliRunner().invoke(main, ["monitor", "export", "--monitor", str(path), "--format", "tflite",
                                       "--out", str(tmp_path / "x")])
    assert result.exit_code == 2


def test_online_oracle_on_onnxruntime_matches_torch(monitor_file):
    pytest.importorskip("onnxruntime")
    from selforacle.monitors import load_monitor
    from selforacle.oracle import OnlineOracle

    path, _, _ = monitor_file
    m = load_monitor(path)
    raw = road_frames(12, seed=9)
    raw[6:] //= 4  # darker: the score rises
    a, b = OnlineOracle(m, 0.05), OnlineOracle(m, 0.05, runtime="onnx")
    for frame in raw:
        sa, sb = a.step(frame), b.step(frame)
        assert sb.loss == pytest.approx(sa.loss, rel=1e-4) and sa.state == sb.state
    assert b.theta == a.theta
