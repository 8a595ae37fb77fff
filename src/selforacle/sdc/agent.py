"""The agent that drives the simulator (and the real Udacity simulator through the bridge) with a driving model.

`ModelAgent` follows `selforacle.control.Agent` (called by `selforacle.sim` and `selforacle.bridge`)::

    agent = load_agent("dave2" | "epoch" | "chauffeur" | "path/to/model.pt", speed_limit=30.0)
    agent = load_agent("model.onnx")               # an ONNX driving network, run on onnxruntime (`OnnxAgent`)
    agent = module_agent(my_torch_module)          # any nn.Module taking DAVE-2's preprocessed batch
    steering, throttle = agent(frame, telemetry)   # frame: (160, 320, 3) uint8 RGB; telemetry["speed"] in mph
    agent.reset()                                  # after every simulator restart: forgets the frame history
    agent = load_agent("dave2", runtime="onnx")    # the network on onnxruntime ('auto': onnx when installed)
    agent = with_agent_runtime(agent, "torch")     # the same model on another runtime

Throttle follows the paper: throttle = 1 - steering^2 - (speed / speed_limit)^2, clipped to [-1, 1].
"""

from __future__ import annotations

import os
import warnings
from collections import deque
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from selforacle.errors import DataError, UnknownIdError
from selforacle.runtimes import OnnxNetwork, check_runtime, ort_session, resolve_runtime
from selforacle.sdc.model_input import DrivingPreprocessing, to_tensor_layout
from selforacle.sdc.models import MODELS
from selforacle.sdc.weights import default_weights_path, load_model

#: The speed limit of the throttle rule [mph] (Udacity's top speed).
SPEED_LIMIT = 30.0


def export_agent_network(model: nn.Module, name: str, example: np.ndarray) -> OnnxNetwork:
    """The ONNX twin of the network an agent runs per frame: `frame_features` for Chauffeur (its LSTM head stays
    in torch: cheap, and it keeps the frame history), else the model."""
    method = "frame_features" if name == "chauffeur" else None
    return OnnxNetwork(model, example, method=method, label=f"driving model {name!r}")


def throttle_rule(steering: float, speed: float, speed_limit: float = SPEED_LIMIT) -> float:
    """The paper's throttle: 1 - steering^2 - (speed / limit)^2, clipped to [-1, 1]."""
    value = 1.0 - steering * steering - (speed / speed_limit) ** 2
    return float(min(1.0, max(-1.0, value)))


class SteeringAgent:
    """What every driving-network agent shares: the frame check, and the call that steers from `predict` and sets
    the throttle by the rule (subclasses give `predict` and `speed_limit`)."""

    speed_limit: float
    last_steering: float

    @staticmethod
    def check_frame(frame: np.ndarray) -> np.ndarray:
        """The frame as an array; DataError unless it is RGB uint8 (H, W, 3)."""
        frame = np.asarray(frame)
        if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
            raise DataError(f"expected an RGB uint8 frame (H, W, 3), got {frame.dtype} {frame.shape}")
        return frame

    def predict(self, frame: np.ndarray) -> float:
        """Steering for one RGB uint8 frame (160, 320, 3), clipped to [-1, 1]."""
        raise NotImplementedError

    def __call__(self, frame: np.ndarray, telemetry: Mapping[str, Any]) -> tuple[float, float]:
        """(steering, throttle) for one frame and its telemetry (uses telemetry['speed'] in mph)."""
        steering = self.predict(frame)
        self.last_steering = steering
        speed = float(telemetry.get("speed", 0.0) or 0.0)
        return steering, throttle_rule(steering, speed, self.speed_limit)


class ModelAgent(SteeringAgent):
    """A driving model with its preprocessing and the throttle rule, callable once per frame (an `Agent`).

    Parameters
    ----------
    model : a driving model (put in eval mode): a `torch.nn.Module` taking the preprocessed batch
        (N, 3, H, W) float32 and returning the steering, shape (N,) or (N, 1) (see `selforacle.sdc.models`).
    name : the model's name ('dave2', 'epoch', 'chauffeur'; 'chauffeur' feeds its LSTM a window of frames).
    preprocessing : the crop/resize/YUV step the model was trained with.
    speed_limit : limit of the throttle rule [mph].
    metadata : what the model file says about itself (params, training summary).
    runtime : where the network runs, one of `selforacle.runtimes.RUNTIMES`: 'torch'; 'onnx' (exported in memory, run on
        onnxruntime with one thread, checked against torch on a random frame; for Chauffeur only the per-frame
        CNN, its LSTM head stays in torch); 'auto' (onnx when onnxruntime and onnx import and the export works,
        else torch). The runtime in use is `.runtime` ('torch' or 'onnx').
    """

    def __init__(self, model: nn.Module, name: str, preprocessing: DrivingPreprocessing, *,
                 speed_limit: float = SPEED_LIMIT, metadata: dict[str, Any] | None = None,
                 runtime: str = "torch") -> None:
        if speed_limit <= 0:
            raise ValueError(f"speed_limit must be positive, got {speed_limit}")
        check_runtime(runtime)
        self.model = model.eval()
        self.name = name
        self.preprocessing = preprocessing
        self.speed_limit = float(speed_limit)
        self.metadata = metadata or {}
        self.sequence_length = int(getattr(model, "sequence_length", 1))
        self._history: deque[torch.Tensor] = deque(maxlen=self.sequence_length)
        self.last_steering = 0.0
        self._onnx: OnnxNetwork | None = None
        resolved = resolve_runtime(runtime)
        if resolved == "onnx":
            try:
                self._onnx = export_agent_network(self.model, name, self._example())
            except DataError:
                if runtime != "auto":
                    raise
        self.runtime = "torch" if self._onnx is None else "onnx"

    def _example(self) -> np.ndarray:
        """A random frame (160, 320, 3), preprocessed as a batch of one: what the export is checked on."""
        frame = np.random.default_rng(0).integers(0, 256, (160, 320, 3), dtype=np.uint8)
        return to_tensor_layout(self.preprocessing(frame))[None]

    def reset(self) -> None:
        """Forget the frame history (Chauffeur's LSTM window); call after each simulator restart."""
        self._history.clear()
        self.last_steering = 0.0

    def snapshot(self) -> tuple[list[torch.Tensor], float]:
        """The agent's state (frame history, last steering), for `restore` after a look-ahead."""
        return list(self._history), self.last_steering

    def restore(self, state: tuple[list[torch.Tensor], float]) -> None:
        """Go back to a `snapshot`."""
        self._history.clear()
        self._history.extend(state[0])
        self.last_steering = state[1]

    def predict(self, frame: np.ndarray) -> float:
        """Steering for one RGB uint8 frame (160, 320, 3), clipped to [-1, 1]."""
        frame = self.check_frame(frame)
        x = to_tensor_layout(self.preprocessing(frame))[None]
        chauffeur = self.name == "chauffeur"
        with torch.inference_mode():
            if self._onnx is not None:  # the network that sees the frame (Chauffeur: its per-frame CNN)
                y = torch.from_numpy(self._onnx(x))
            else:
                y = (self.model.frame_features if chauffeur else self.model)(torch.from_numpy(x))
            if chauffeur:
                self._history.append(y[0])
                steering = float(self.model.head(torch.stack(list(self._history)).unsqueeze(0))[0, -1])
            else:
                steering = float(y[0])
        return float(min(1.0, max(-1.0, steering)))

    def __repr__(self) -> str:
        runtime = "" if self.runtime == "torch" else f", runtime={self.runtime!r}"
        return f"Agent({self.name!r}, speed_limit={self.speed_limit}{runtime})"


#: The old name of `ModelAgent` (the agent protocol is `selforacle.control.Agent`).
Agent = ModelAgent


def module_agent(module: nn.Module, *, preprocessing: DrivingPreprocessing | None = None,
                 speed_limit: float = SPEED_LIMIT, name: str | None = None) -> ModelAgent:
    """A user's driving network as an agent: `module` takes the batch that `preprocessing` (default: DAVE-2's
    crop, resize to 66x200 and YUV, as (N, 3, 66, 200) float32) makes of a frame and returns the steering."""
    if not isinstance(module, nn.Module):
        raise TypeError(f"expected a torch.nn.Module, got {type(module).__name__}")
    label = name or f"module:{type(module).__name__}"
    return ModelAgent(module, label, preprocessing or DrivingPreprocessing(), speed_limit=speed_limit,
                      metadata={"model": label})


def torchscript_agent(path: Path, speed_limit: float = SPEED_LIMIT) -> ModelAgent:
    """A TorchScript driving network (see `selforacle.sdc.plugins`) with DAVE-2's preprocessing and the throttle
    rule; DataError when the file does not load."""
    try:
        with warnings.catch_warnings():  # torch 2.13 marks TorchScript deprecated; the files still load
            warnings.simplefilter("ignore", DeprecationWarning)
            model = torch.jit.load(str(path), map_location="cpu")
    except RuntimeError as exc:
        raise DataError(f"{path}: not a loadable TorchScript file ({str(exc).splitlines()[0]})") from None
    agent = module_agent(model, speed_limit=speed_limit, name="torchscript")
    agent.metadata["file"] = str(path)
    return agent


#: The input layouts an ONNX driving network may take: channels first or channels last.
ONNX_LAYOUTS = ("NCHW", "NHWC")


class OnnxAgent(SteeringAgent):
    """A driving network in an ONNX file, run on onnxruntime (one thread), with DAVE-2's preprocessing and the
    throttle rule (an `Agent`).

    The network takes DAVE-2's input as float32 raw YUV values in [0, 255] (it scales them itself), either
    channels first (N, 3, 66, 200) or channels last (N, 66, 200, 3), read from its input's shape (a Keras model
    converted with tf2onnx is channels last); it returns one steering value per frame, shape (N,) or (N, 1). One
    frame at a time, no history (a network over a window of frames, as Chauffeur's LSTM, does not fit). The
    runtime is always 'onnx'. DataError when onnxruntime is missing, the file does not load, or its input or
    output does not fit that contract.
    """

    runtime = "onnx"

    def __init__(self, path: str | os.PathLike, *, speed_limit: float = SPEED_LIMIT,
                 preprocessing: DrivingPreprocessing | None = None) -> None:
        if speed_limit <= 0:
            raise ValueError(f"speed_limit must be positive, got {speed_limit}")
        resolve_runtime("onnx")
        self.path = Path(path)
        self.preprocessing = preprocessing or DrivingPreprocessing()
        self.speed_limit = float(speed_limit)
        self.name = "onnx"
        self.last_steering = 0.0
        try:
            self.session = ort_session(str(self.path))
        except Exception as exc:  # onnxruntime raises its own kinds for a file it cannot load
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise DataError(f"{self.path}: not a loadable ONNX file ({first})") from None
        self.layout = self._layout()
        self.metadata: dict[str, Any] = {"model": "onnx", "file": str(self.path), "layout": self.layout}
        frame = np.random.default_rng(0).integers(0, 256, (160, 320, 3), dtype=np.uint8)
        out = self._run(frame)
        if out.size != 1 or not np.isfinite(out).all():
            raise DataError(f"{self.path}: the network must return one finite steering value per frame, got "
                            f"{out.size} value(s) for one frame")

    def _layout(self) -> str:
        """'NCHW' or 'NHWC' from the network's one float input (DataError when it fits neither)."""
        inputs = self.session.get_inputs()
        if len(inputs) != 1:
            raise DataError(f"{self.path}: the network must take one input, it takes {len(inputs)}")
        shape, kind = list(inputs[0].shape), inputs[0].type
        if kind != "tensor(float)":
            raise DataError(f"{self.path}: the input must be float32 (tensor(float)), it is {kind}")
        h, w = self.preprocessing.height, self.preprocessing.width

        def fits(dims: list) -> bool:  # a named size must be DAVE-2's (a symbolic one takes any)
            return all(not isinstance(d, int) or d == e for d, e in zip(dims, (h, w), strict=True))

        if len(shape) == 4 and shape[1] == 3 and fits(shape[2:]):
            return "NCHW"
        if len(shape) == 4 and shape[3] == 3 and fits(shape[1:3]):
            return "NHWC"
        raise DataError(f"{self.path}: input shape {shape} fits neither (N, 3, {h}, {w}) nor (N, {h}, {w}, 3)")

    def _run(self, frame: np.ndarray) -> np.ndarray:
        """The network's output for one RGB uint8 frame (H, W, 3), flattened."""
        x = self.preprocessing(frame).astype(np.float32)[None]  # (1, h, w, 3) YUV in [0, 255]
        if self.layout == "NCHW":
            x = np.ascontiguousarray(x.transpose(0, 3, 1, 2))
        name = self.session.get_inputs()[0].name
        return np.asarray(self.session.run(None, {name: x})[0], dtype=np.float64).reshape(-1)

    def reset(self) -> None:
        """Nothing to forget but the last steering (the network sees one frame at a time)."""
        self.last_steering = 0.0

    def snapshot(self) -> tuple[list, float]:
        """The agent's state (no frame history), for `restore` after a look-ahead."""
        return [], self.last_steering

    def restore(self, state: tuple[list, float]) -> None:
        """Go back to a `snapshot`."""
        self.last_steering = state[1]

    def predict(self, frame: np.ndarray) -> float:
        """Steering for one RGB uint8 frame (160, 320, 3), clipped to [-1, 1]."""
        frame = self.check_frame(frame)
        return float(min(1.0, max(-1.0, float(self._run(frame)[0]))))

    def __repr__(self) -> str:
        return f"OnnxAgent({str(self.path)!r}, layout={self.layout!r}, speed_limit={self.speed_limit})"


def with_agent_runtime(agent: Any, runtime: str) -> Any:
    """`agent` with its network on `runtime` (one of `selforacle.runtimes.RUNTIMES`): a new `ModelAgent` (same model, fresh
    history) when the runtime changes, else `agent` itself. An agent that is not a `ModelAgent` only runs as it
    is: an `OnnxAgent` (always on onnxruntime) is itself for every runtime; a plugin's callable is itself for
    'torch' and 'auto' and a DataError for 'onnx'."""
    check_runtime(runtime)
    if not isinstance(agent, ModelAgent):
        if runtime == "onnx" and getattr(agent, "runtime", None) != "onnx":
            raise DataError(f"agent {agent!r} is not a driving-model agent (selforacle.sdc.agent.ModelAgent): "
                            "its network cannot be moved to onnxruntime; use the model runtime 'torch'")
        return agent
    if runtime == agent.runtime or (runtime == "auto" and agent.runtime == "onnx"):
        return agent
    return ModelAgent(agent.model, agent.name, agent.preprocessing, speed_limit=agent.speed_limit,
                      metadata=dict(agent.metadata), runtime=runtime)


def load_agent(spec: str | os.PathLike, *, speed_limit: float = SPEED_LIMIT, runtime: str = "torch") -> Any:
    """An Agent from a model name (shipped default weights) or a model file written by `sdc train`; or an agent
    from a plugin name, 'module:factory' or a TorchScript file (see `selforacle.sdc.plugins`), its network on
    `runtime` (one of `selforacle.runtimes.RUNTIMES`, see `ModelAgent` and `with_agent_runtime`); or an
    `OnnxAgent` from a file ending in .onnx, on onnxruntime whatever `runtime` says.

    Raises UnknownIdError for a name that is neither a model nor an existing file, DataError for a missing or
    invalid file (a path-like spec: one with a separator or a .pt suffix), an unknown runtime, or 'onnx' where
    onnxruntime is missing or the network does not export.
    """
    check_runtime(runtime)
    return with_agent_runtime(_load_agent(spec, speed_limit), runtime)


def _load_agent(spec: str | os.PathLike, speed_limit: float) -> Any:
    """`load_agent` on torch."""
    from selforacle.sdc import plugins

    text = str(spec)
    if text in MODELS:
        path = default_weights_path(text)
        if not path.is_file():
            raise DataError(f"no default weights for {text!r} at {path}; train them with "
                            "`python benchmarks/train_default_models.py` (see docs/driving-models.md)")
    else:
        path = Path(text)
        if not path.is_file():
            agent = plugins.plugin_or_factory_agent(text, speed_limit)
            if agent is not None:
                return agent
            if os.sep in text or "/" in text or path.suffix in (".pt", ".onnx"):
                raise DataError(f"driving-model file not found: {path}")
            raise UnknownIdError("agent", text, (*plugins.agent_names(), "module:factory", "PATH.pt", "PATH.onnx"))
        if path.suffix.lower() == ".onnx":
            return OnnxAgent(path, speed_limit=speed_limit)
        if plugins.is_torchscript(path):
            return torchscript_agent(path, speed_limit)
    model, prep, meta = load_model(path)
    return ModelAgent(model, meta["model"], prep, speed_limit=speed_limit, metadata=meta)
