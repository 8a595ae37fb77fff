"""The driving agents on onnxruntime: same steering as torch (Chauffeur's frame history included), runtime choice."""

from __future__ import annotations

import sys

import numpy as np
import pytest
import torch
from torch import nn

from selforacle.errors import DataError
from selforacle.runtimes import RUNTIMES, resolve_runtime
from selforacle.sdc.agent import ModelAgent, load_agent, module_agent, with_agent_runtime
from selforacle.sdc.model_input import DrivingPreprocessing
from selforacle.sdc.models import MODELS, build_model
from selforacle.sdc.weights import default_weights_path

pytest.importorskip("onnxruntime")
pytest.importorskip("onnx")


def _frames(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, 160, 320, 3), dtype=np.uint8)


def _random_agent(name: str) -> ModelAgent:
    torch.manual_seed(0)
    return ModelAgent(build_model(name).eval(), name, DrivingPreprocessing())


def _steerings(agent: ModelAgent, frames: np.ndarray) -> np.ndarray:
    return np.array([agent.predict(f) for f in frames])


@pytest.mark.parametrize("name", list(MODELS))
def test_onnx_agent_steers_as_the_torch_agent(name: str) -> None:
    torch_agent = _random_agent(name)
    onnx_agent = with_agent_runtime(torch_agent, "onnx")
    assert (torch_agent.runtime, onnx_agent.runtime) == ("torch", "onnx")
    assert onnx_agent.model is torch_agent.model and onnx_agent.name == name
    assert "runtime='onnx'" in repr(onnx_agent) and "runtime" not in repr(torch_agent)
    assert not any(m.training for m in torch_agent.model.modules())  # the export leaves the model in eval mode
    frames = _frames(12, seed=1)
    expected = _steerings(torch_agent, frames)
    got = _steerings(onnx_agent, frames)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-5)
    assert np.ptp(expected) > 0  # the frames make a difference
    for agent in (torch_agent, onnx_agent):
        agent.reset()
    again = frames[::-1]
    np.testing.assert_allclose(_steerings(onnx_agent, again), _steerings(torch_agent, again), rtol=0, atol=1e-5)
    if name == "chauffeur":  # the history of the window matters, and both agents keep it alike
        assert len(onnx_agent._history) == onnx_agent.sequence_length == 10
        assert onnx_agent.predict(frames[0]) != pytest.approx(expected[0], abs=1e-6)


@pytest.mark.parametrize("name", [n for n in MODELS if default_weights_path(n).is_file()])
def test_shipped_models_load_on_onnx(name: str) -> None:
    onnx_agent, torch_agent = load_agent(name, runtime="onnx"), load_agent(name)
    assert onnx_agent.runtime == "onnx" and onnx_agent.metadata["model"] == name
    frames = _frames(4, seed=2)
    np.testing.assert_allclose(_steerings(onnx_agent, frames), _steerings(torch_agent, frames), rtol=0, atol=1e-5)
    steering, throttle = onnx_agent(frames[0], {"speed": 10.0})
    assert -1.0 <= steering <= 1.0 and -1.0 <= throttle <= 1.0


def test_auto_is_onnx_when_installed_and_runtimes_are_checked() -> None:
    assert RUNTIMES == ("auto", "torch", "onnx")
    assert resolve_runtime("auto") == "onnx"
    agent = _random_agent("dave2")
    assert with_agent_runtime(agent, "torch") is agent
    auto = with_agent_runtime(agent, "auto")
    assert auto.runtime == "onnx" and with_agent_runtime(auto, "auto") is auto
    assert with_agent_runtime(auto, "torch").runtime == "torch"
    with pytest.raises(DataError, match="auto, torch, onnx"):
        with_agent_runtime(agent, "tensorrt")
    with pytest.raises(DataError, match="unknown runtime 'gpu'"):
        load_agent("dave2", runtime="gpu")
    with pytest.raises(DataError, match="unknown runtime"):
        ModelAgent(build_model("dave2"), "dave2", DrivingPreprocessing(), runtime="Onnx")


def test_without_onnxruntime_onnx_fails_and_auto_falls_back(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # `import onnxruntime` raises ImportError
    assert resolve_runtime("auto") == "torch"
    agent = _random_agent("epoch")
    with pytest.raises(DataError, match=r"selforacle\[export\]"):
        with_agent_runtime(agent, "onnx")
    with pytest.raises(DataError, match=r"selforacle\[export\]"):
        ModelAgent(agent.model, "epoch", DrivingPreprocessing(), runtime="onnx")
    assert with_agent_runtime(agent, "auto").runtime == "torch"


class _Noisy(nn.Module):
    """Exports, but onnxruntime's random numbers are not torch's: the check at construction catches it."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x.mean(dim=(1, 2, 3)) * 0 + torch.rand(x.shape[0])


class _Spectral(nn.Module):
    """An operator the ONNX exporter does not support."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.fft.rfft(x.flatten(1)).abs()[:, :1]


def test_other_networks_export_when_they_can() -> None:
    torch.manual_seed(0)
    torch_agent = module_agent(build_model("dave2").eval(), name="mine")
    onnx_agent = with_agent_runtime(torch_agent, "onnx")
    frames = _frames(3, seed=3)
    np.testing.assert_allclose(_steerings(onnx_agent, frames), _steerings(torch_agent, frames), rtol=0, atol=1e-5)
    with pytest.raises(DataError, match="does not reproduce torch"):
        with_agent_runtime(module_agent(_Noisy()), "onnx")
    with pytest.raises(DataError, match="cannot run on onnxruntime"):
        with_agent_runtime(module_agent(_Spectral()), "onnx")
    assert with_agent_runtime(module_agent(_Spectral()), "auto").runtime == "torch"


def test_plain_callables_only_run_on_torch() -> None:
    def straight(frame: np.ndarray, telemetry: dict) -> tuple[float, float]:
        return 0.0, 0.5

    assert with_agent_runtime(straight, "torch") is straight and with_agent_runtime(straight, "auto") is straight
    with pytest.raises(DataError, match="not a driving-model agent"):
        with_agent_runtime(straight, "onnx")


def test_make_agent_puts_a_module_on_the_runtime() -> None:
    from selforacle.sim.agent_specs import make_agent

    agent = make_agent(build_model("dave2").eval(), None, runtime="onnx")
    assert isinstance(agent, ModelAgent) and agent.runtime == "onnx"


class _Stop(Exception):
    pass


def test_run_grid_loads_agents_on_its_runtime(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    from selforacle.study import grid

    calls = []

    def fake_load_agent(spec: str, **kwargs) -> str:
        calls.append((spec, kwargs))
        return "agent"

    def fake_drive(agent, *args, **kwargs):
        raise _Stop

    monkeypatch.setattr(grid, "load_agent", fake_load_agent)
    monkeypatch.setattr(grid, "drive", fake_drive)
    runs = [grid.GridRun("dave2", "lake", "nominal")]
    with pytest.raises(_Stop):
        grid.run_grid(tmp_path, runs, progress=False, runtime="onnx")
    assert calls == [("dave2", {"runtime": "onnx"})]
    with pytest.raises(_Stop):
        grid.run_grid(tmp_path, runs, progress=False)
    assert calls[-1] == ("dave2", {"runtime": "torch"})
    with pytest.raises(DataError, match="unknown runtime"):
        grid.run_grid(tmp_path, runs, progress=False, runtime="fast")
    factory_calls = []
    with pytest.raises(_Stop):
        grid.run_grid(tmp_path, runs, progress=False, runtime="onnx", agent_factory=factory_calls.append)
    assert factory_calls == ["dave2"] and len(calls) == 2


def test_channels_last_restores_the_default_layout_even_on_error() -> None:
    from selforacle.runtimes import channels_last

    net = torch.nn.Sequential(torch.nn.Conv2d(3, 4, 3), torch.nn.Flatten(), torch.nn.Linear(4 * 6 * 6, 1))
    weight = net[0].weight
    with pytest.raises(RuntimeError, match="inside"), channels_last(net):
        assert weight.is_contiguous(memory_format=torch.channels_last) and not weight.is_contiguous()
        raise RuntimeError("inside")
    assert net[0].weight is weight and weight.is_contiguous()
