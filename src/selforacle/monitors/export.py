"""Export a fitted reconstructor for deployment: TorchScript or ONNX, with theta per epsilon and k as metadata.

The exported graph maps prepared frames as a float tensor (N, 3, H, W), RGB in [0, 1] (the monitor's
preprocessing, then /255, channels first) to the per-frame error (N,). The metadata (JSON) carries what a
deployment needs besides the graph: the kind, the preprocessing, theta for every stored epsilon, the gamma fit
and the filter k. TorchScript keeps it as the extra file `selforacle.json`; ONNX as the metadata property
`selforacle`. Sequence (LSTM) and feature-based (DeepRoad) monitors are not exported.

torch 2.13 marks TorchScript and its ONNX exporter deprecated (their warnings are silenced here); the newer
dynamo exporter needs onnxscript and took 48 s instead of 12 s for an SAE on this machine, so the TorchScript-based
one is used while torch still ships it.
"""

from __future__ import annotations

import io
import json
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from selforacle.errors import DataError
from selforacle.fileio import replacing
from selforacle.runtimes import export_onnx

FORMATS = ("torchscript", "onnx")
METADATA_KEY = "selforacle"
EXTRA_FILE = "selforacle.json"


class ErrorModel(nn.Module):
    """A reconstructor's network and its error: x -> mean squared pixel error per frame."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (self.net(x).view_as(x) - x).pow(2).flatten(1).mean(dim=1)


def single_image_reconstructor(monitor: Any) -> bool:
    """True for reconstructors scored one frame at a time by the common code (not LSTM, not DeepRoad)."""
    from selforacle.monitors.reconstructor import ReconstructorMonitor

    return isinstance(monitor, ReconstructorMonitor) and int(getattr(monitor, "context_frames", 0)) == 0


def error_model(monitor: Any) -> ErrorModel:
    """The exportable module of a fitted single-image reconstructor; DataError for other kinds."""
    from selforacle.monitors.reconstructor import to_tensor

    if not single_image_reconstructor(monitor):
        raise DataError(f"kind {monitor.kind!r} cannot be exported: only single-image reconstructors "
                        "(sae, dae, cae, vae and plugins built on them) have a one-frame error graph")
    model = ErrorModel(monitor.net_).eval()
    c, h, w = monitor.image_shape
    frames = np.random.default_rng(0).integers(0, 256, (2, h, w, c), dtype=np.uint8)
    with torch.inference_mode():
        got = model(to_tensor(frames)).double()
    expected = torch.from_numpy(monitor.score(frames))
    if not torch.allclose(got, expected, rtol=1e-4, atol=1e-7):
        raise DataError(f"kind {monitor.kind!r}: its error is not the reconstruction MSE; it cannot be exported")
    return model


def export_metadata(monitor: Any) -> dict[str, Any]:
    """What travels with the exported graph: kind, input, preprocessing, thresholds, gamma, filter k."""
    return {
        "format": "selforacle-export", "format_version": 1, "kind": monitor.kind,
        "input": {"shape": ["N", *monitor.image_shape], "dtype": "float32", "range": [0.0, 1.0],
                  "layout": "NCHW, RGB; prepared frame / 255"},
        "output": "per-frame error (N,)",
        "preprocessing": monitor.preprocessing.to_dict(),
        "thresholds": {repr(float(e)): float(t) for e, t in monitor.thresholds_.items()},
        "filter_k": int(monitor.filter_k_),
        "gamma": monitor.gamma_.to_dict(),
    }


def export_monitor(monitor: Any, path: str | os.PathLike, fmt: str) -> dict[str, Any]:
    """Write `monitor` to `path` as `fmt` ('torchscript' or 'onnx'), atomically; returns the metadata."""
    if fmt not in FORMATS:
        raise DataError(f"unknown export format {fmt!r}; choose from {', '.join(FORMATS)}")
    model = error_model(monitor)
    meta = export_metadata(monitor)
    text = json.dumps(meta, sort_keys=True)
    example = torch.rand(1, *monitor.image_shape)
    if fmt == "torchscript":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            traced = torch.jit.trace(model, example)
        with replacing(path, suffix=".pt") as tmp:
            traced.save(str(tmp), _extra_files={EXTRA_FILE: text})
        return meta
    with replacing(path, suffix=".onnx") as tmp:
        onnx = export_onnx(model, example, tmp, input_name="frames", output_name="error")
        graph = onnx.load(str(tmp))
        prop = graph.metadata_props.add()
        prop.key, prop.value = METADATA_KEY, text
        onnx.save(graph, str(tmp))
    return meta


def read_export_metadata(path: str | os.PathLike) -> dict[str, Any]:
    """The metadata of an exported monitor file (TorchScript or ONNX), read without running the graph."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"exported monitor not found: {path}")
    if path.suffix == ".onnx":
        import onnx

        props = {p.key: p.value for p in onnx.load(str(path), load_external_data=False).metadata_props}
        if METADATA_KEY not in props:
            raise DataError(f"{path} has no {METADATA_KEY!r} metadata: not exported by selforacle")
        return json.loads(props[METADATA_KEY])
    extra = {EXTRA_FILE: ""}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    except RuntimeError as exc:
        raise DataError(f"{path}: not a TorchScript file ({str(exc).splitlines()[0]})") from None
    if not extra[EXTRA_FILE]:
        raise DataError(f"{path} has no {EXTRA_FILE}: not exported by selforacle")
    return json.loads(extra[EXTRA_FILE])


class OnnxErrors:
    """Per-frame errors of prepared uint8 frames with onnxruntime (one thread by default), like `monitor.score`.

    `model` is an exported .onnx file (its metadata is then in `.metadata`) or the bytes of an ONNX graph.
    """

    def __init__(self, model: str | os.PathLike | bytes, *, threads: int = 1) -> None:
        from selforacle.runtimes import ort_session, resolve_runtime

        resolve_runtime("onnx")  # DataError when onnx/onnxruntime are missing
        self.session = ort_session(model if isinstance(model, bytes) else str(model), threads=threads)
        self.metadata = None if isinstance(model, bytes) else read_export_metadata(model)

    def __call__(self, frames: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(np.asarray(frames).transpose(0, 3, 1, 2), dtype=np.float32) / np.float32(255.0)
        return self.session.run(None, {"frames": x})[0].astype(np.float64)


class OnnxStream:
    """`FrameStream` twin: one raw frame at a time, scored by onnxruntime."""

    def __init__(self, monitor: Any, errors: OnnxErrors) -> None:
        self.monitor, self.errors = monitor, errors

    def push(self, frame: np.ndarray) -> float | None:
        value = float(self.errors(self.monitor.preprocess(frame)[None])[0])
        return value if np.isfinite(value) else None


def fused_errors(monitor: Any, *, threads: int = 1) -> OnnxErrors:
    """The error graph of a single-image reconstructor (`error_model`), exported in memory, on onnxruntime;
    DataError for other kinds and scores."""
    buffer = io.BytesIO()
    export_onnx(error_model(monitor), torch.rand(1, *monitor.image_shape), buffer, input_name="frames",
                output_name="error")
    return OnnxErrors(buffer.getvalue(), threads=threads)


class OnnxMonitor:
    """A fitted single-image reconstructor whose online scoring runs on onnxruntime (benchmarks/results-export.md:
    faster on one core); thresholds, filter k and preprocessing stay the monitor's. What `OnlineOracle` needs."""

    #: A single-image reconstructor reads frames only, scored frame by frame.
    reads_telemetry = False
    scores_recordings = False

    def __init__(self, monitor: Any, *, threads: int = 1) -> None:
        self.monitor = monitor
        self.errors = fused_errors(monitor, threads=threads)
        self.kind, self.filter_k_, self.preprocess = monitor.kind, monitor.filter_k_, monitor.preprocess

    def threshold(self, epsilon: float) -> float:
        return self.monitor.threshold(epsilon)

    def score(self, frames: np.ndarray, groups: np.ndarray | None = None) -> np.ndarray:
        return self.errors(frames)

    def stream(self) -> OnnxStream:
        return OnnxStream(self.monitor, self.errors)


#: Runtimes of the online oracle's per-frame scoring.
RUNTIMES = ("torch", "onnx")


def with_runtime(monitor: Any, runtime: str) -> Any:
    """The monitor itself for 'torch', an `OnnxMonitor` around it for 'onnx'."""
    if runtime not in RUNTIMES:
        raise DataError(f"unknown runtime {runtime!r}; choose from {', '.join(RUNTIMES)}")
    return monitor if runtime == "torch" else OnnxMonitor(monitor)
