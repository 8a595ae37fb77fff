"""Batched scoring on onnxruntime: a fitted monitor's heavy networks swapped for ONNX twins, in memory.

Why: on one core onnxruntime scores these small convolutional reconstructors 1.6-2.6x faster than torch
(benchmarks/results-scoring-runtime.md), and the study scores ~280k frames with six monitors. Each monitor kind names its
parts to swap (`onnx_parts`: attribute path -> example input); everything else (preprocessing, the score's
measures, filters, thresholds) stays the monitor's own torch/numpy code, so the scores are the same to ~1e-6
(checked on random frames when the parts are swapped). Kinds that need gradients (white-box) name no parts.
"""

from __future__ import annotations

import contextlib
from typing import Any

import numpy as np
import torch
from torch import nn

from selforacle.errors import DataError
from selforacle.runtimes import OnnxNetwork, resolve_runtime


class OnnxModule(nn.Module):
    """A module's forward (one tensor in, one out, batch axis first) on onnxruntime (`runtimes.OnnxNetwork`).

    Other attributes are looked up on the original module, so its helper methods (an encoder's `encode`) keep
    working in torch.
    """

    def __init__(self, module: nn.Module, example: torch.Tensor, *, label: str = "monitor") -> None:
        super().__init__()
        object.__setattr__(self, "network", OnnxNetwork(module, example.numpy(), label=label))
        object.__setattr__(self, "original", module)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.from_numpy(self.network(x.numpy()))

    def __getattr__(self, name: str) -> Any:
        try:
            return super().__getattr__(name)
        except AttributeError:
            return getattr(object.__getattribute__(self, "original"), name)


def _swap(owner: Any, path: str, module: nn.Module) -> None:
    *parents, leaf = path.split(".")
    for name in parents:
        owner = getattr(owner, name)
    setattr(owner, leaf, module)


def _get(owner: Any, path: str) -> Any:
    for name in path.split("."):
        owner = getattr(owner, name)
    return owner


def onnx_scoring(monitor: Any, *, check_frames: int = 4, rtol: float = 1e-4) -> Any:
    """`monitor` with its scoring on onnxruntime (changed in place, for scoring only: do not save it).

    A single-image reconstructor whose score is the plain MSE gets one fused graph (network and error,
    `error_graph_`); other kinds get their `onnx_parts` swapped. Scores `check_frames` random frames before and
    after; DataError (and the monitor restored) when they differ by more than `rtol` (relative), so a graph the
    exporter gets wrong never scores a study.
    """
    from selforacle.monitors.export import fused_errors, single_image_reconstructor

    parts = monitor.onnx_parts()
    if not parts:
        return monitor
    h, w, c = monitor.preprocessing.shape
    context = int(monitor.context_frames)
    frames = np.random.default_rng(0).integers(0, 256, (check_frames + context, h, w, c), dtype=np.uint8)
    expected = monitor.score_selected(frames)
    originals = {path: _get(monitor, path) for path in parts}
    fused = None
    if single_image_reconstructor(monitor):
        with contextlib.suppress(DataError):  # the plain MSE: one fused graph (network and error) is fastest
            fused = fused_errors(monitor)
    if fused is not None:
        monitor.error_graph_ = fused
    else:
        for path, example in parts.items():
            _swap(monitor, path, OnnxModule(originals[path], example, label=f"kind {monitor.kind!r} {path}"))
    got = monitor.score_selected(frames)
    scale = np.maximum(np.abs(expected), 1e-12)
    if not np.array_equal(np.isnan(got), np.isnan(expected)) or np.nanmax(np.abs(got - expected) / scale) > rtol:
        monitor.__dict__.pop("error_graph_", None)
        for path, module in originals.items():
            _swap(monitor, path, module)
        raise DataError(f"kind {monitor.kind!r}: its onnxruntime scores differ from torch's; score it with torch")
    monitor.scoring_runtime_ = "onnx"
    return monitor


def with_scoring_runtime(monitor: Any, runtime: str) -> Any:
    """The monitor for batched scoring on `runtime` ('auto', 'torch', 'onnx'); see `onnx_scoring`."""
    return onnx_scoring(monitor) if resolve_runtime(runtime) == "onnx" else monitor
