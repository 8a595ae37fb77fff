"""A driving network brought as an ONNX file: `sim run --agent model.onnx` drives it on onnxruntime, channels
first or last, with DAVE-2's preprocessing; a file that does not fit the contract is a one-line error."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pandas as pd
import pytest
import torch
from click.testing import CliRunner
from torch import nn

from selforacle.cli import main
from selforacle.errors import DataError
from selforacle.sdc.agent import OnnxAgent, load_agent, module_agent, with_agent_runtime

pytest.importorskip("onnxruntime")
pytest.importorskip("onnx")


class TinyDriver(nn.Module):
    """A tiny driving network with DAVE-2's contract: (N, 3, 66, 200) raw YUV in [0, 255] -> (N,) steering."""

    def __init__(self) -> None:
        super().__init__()
        self.conv = nn.Conv2d(3, 4, 5, stride=4)
        self.head = nn.Linear(4, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        features = torch.relu(self.conv(x / 127.5 - 1.0)).mean(dim=(2, 3))
        return torch.tanh(self.head(features)).squeeze(-1)


class ChannelsLast(nn.Module):
    """The same network taking (N, 66, 200, 3), as a Keras model converted with tf2onnx does; output (N, 1)."""

    def __init__(self, inner: nn.Module) -> None:
        super().__init__()
        self.inner = inner

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.inner(x.permute(0, 3, 1, 2)).unsqueeze(-1)


def export(module: nn.Module, example: torch.Tensor, path) -> None:
    with warnings.catch_warnings():  # torch marks the TorchScript-based exporter deprecated; it still exports
        warnings.simplefilter("ignore")
        torch.onnx.export(module.eval(), (example,), str(path), dynamo=False, input_names=["x"],
                          output_names=["steering"], dynamic_axes={"x": {0: "n"}, "steering": {0: "n"}})


@pytest.fixture()
def network() -> nn.Module:
    torch.manual_seed(0)
    return TinyDriver().eval()


def _frames(n: int) -> np.ndarray:
    return np.random.default_rng(3).integers(0, 256, (n, 160, 320, 3), dtype=np.uint8)


def test_sim_run_drives_an_onnx_model(network, tmp_path):
    model = tmp_path / "model.onnx"
    export(network, torch.zeros(1, 3, 66, 200), model)
    out = tmp_path / "run"
    result = CliRunner().invoke(main, ["sim", "run", "--track", "lake", "--agent", str(model), "--out", str(out),
                                       "--laps", "1", "--max-seconds", "2", "--quiet", "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    assert summary["frames"] == 24 and "OnnxAgent" in summary["extra"]["agent"]  # 2 s at 12 fps
    log = pd.read_csv(out / "driving_log.csv")
    assert len(log) == 24 and all((out / "IMG" / p.split("/")[-1]).is_file() for p in log["center"])


def test_onnx_agent_steers_as_the_torch_module_in_either_layout(network, tmp_path):
    export(network, torch.zeros(1, 3, 66, 200), tmp_path / "nchw.onnx")
    export(ChannelsLast(network), torch.zeros(1, 66, 200, 3), tmp_path / "nhwc.onnx")
    first, last = load_agent(tmp_path / "nchw.onnx"), load_agent(tmp_path / "nhwc.onnx")
    assert isinstance(first, OnnxAgent) and (first.layout, last.layout) == ("NCHW", "NHWC")
    reference = module_agent(network)
    for frame in _frames(5):
        expected = reference.predict(frame)
        assert first.predict(frame) == pytest.approx(expected, abs=1e-5)
        assert last.predict(frame) == pytest.approx(expected, abs=1e-5)
    steering, throttle = first(_frames(1)[0], {"speed": 12.0})
    assert throttle == pytest.approx(1 - steering**2 - (12.0 / 30.0) ** 2, abs=1e-9)
    for runtime in ("auto", "torch", "onnx"):  # an ONNX file runs on onnxruntime whatever the runtime says
        assert with_agent_runtime(first, runtime) is first
        assert load_agent(tmp_path / "nchw.onnx", runtime=runtime).runtime == "onnx"


def test_onnx_files_that_do_not_fit_are_one_line_errors(network, tmp_path):
    export(network, torch.zeros(1, 3, 32, 32), tmp_path / "small.onnx")  # 32x32 frames: not DAVE-2's input
    with pytest.raises(DataError, match=r"fits neither \(N, 3, 66, 200\) nor \(N, 66, 200, 3\)"):
        load_agent(tmp_path / "small.onnx")

    class TwoValues(nn.Module):
        def forward(self, x):
            return x.mean(dim=(2, 3))[:, :2]

    export(TwoValues(), torch.zeros(1, 3, 66, 200), tmp_path / "two.onnx")
    with pytest.raises(DataError, match="one finite steering value per frame, got 2"):
        load_agent(tmp_path / "two.onnx")
    (tmp_path / "bad.onnx").write_text("not a network")
    with pytest.raises(DataError, match="not a loadable ONNX file"):
        load_agent(tmp_path / "bad.onnx")
    with pytest.raises(DataError, match="driving-model file not found"):
        load_agent(tmp_path / "missing.onnx")
