"""Where networks run: torch, or onnxruntime (one thread); one list, one rule and one exported-network wrapper
for the driving agents (`sdc.agent`) and batched monitor scoring (`monitors.onnx_scoring`).

On one core onnxruntime runs this project's small convolutional networks 1.5-4x faster than torch
(benchmarks/results-export.md, benchmarks/bench_agent_runtime.py). torch and onnxruntime are imported only when
a network is exported, so the CLI can offer the choices cheaply.
"""

from __future__ import annotations

import io
import os
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

import numpy as np

from selforacle.errors import DataError

if TYPE_CHECKING:
    import torch
    from torch import nn

#: How closely an exported network must reproduce torch on its example.
RTOL, ATOL = 1e-4, 1e-5

#: The runtimes of the driving models and of batched monitor scoring; 'auto' is 'onnx' when onnx and
#: onnxruntime both import, else 'torch'.
RUNTIMES = ("auto", "torch", "onnx")

INSTALL_HINT = "pip install 'selforacle[export]'"


@contextmanager
def channels_last(module: nn.Module) -> Iterator[nn.Module]:
    """Train `module` with its 4-D weights in the channels-last layout, then put them back in the default one.

    oneDNN's channels-last convolutions are faster on a CPU: 20-35% less time per training batch for DAVE-2,
    Epoch, Chauffeur and the LSTM monitor here (benchmarks/results.md); the results agree to float
    rounding. Saved weights and later inference keep the default layout.
    """
    import torch

    module.to(memory_format=torch.channels_last)
    try:
        yield module
    finally:
        module.to(memory_format=torch.contiguous_format)


def onnx_available() -> bool:
    """True when onnx (export) and onnxruntime (inference) both import."""
    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


def check_runtime(runtime: str) -> str:
    """`runtime` if it is one of RUNTIMES, else DataError listing them."""
    if runtime not in RUNTIMES:
        raise DataError(f"unknown runtime {runtime!r}; choose from {', '.join(RUNTIMES)}")
    return runtime


def resolve_runtime(runtime: str) -> str:
    """'torch' or 'onnx' for one of RUNTIMES ('auto': onnx when available); DataError for 'onnx' without
    onnx/onnxruntime."""
    check_runtime(runtime)
    if runtime == "auto":
        return "onnx" if onnx_available() else "torch"
    if runtime == "onnx" and not onnx_available():
        raise DataError(f"the runtime 'onnx' needs onnx and onnxruntime: {INSTALL_HINT}")
    return runtime


def export_onnx(model: nn.Module, example: torch.Tensor, path: str | os.PathLike | io.BytesIO, *, input_name: str,
                output_name: str):
    """torch.onnx.export with a dynamic batch axis (the TorchScript-based exporter); returns the onnx module."""
    import torch

    try:
        import onnx
    except ImportError:
        raise DataError(f"ONNX export needs the onnx package: {INSTALL_HINT}") from None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", FutureWarning)
        target = path if isinstance(path, io.BytesIO) else str(path)
        torch.onnx.export(model, (example,), target, dynamo=False, input_names=[input_name],
                          output_names=[output_name], dynamic_axes={input_name: {0: "n"}, output_name: {0: "n"}})
    return onnx


def ort_session(graph: bytes | str, *, threads: int = 1) -> Any:
    """An onnxruntime CPU session of `graph` (bytes or a file) with `threads` intra-op threads and one inter-op."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    return ort.InferenceSession(graph, options, providers=["CPUExecutionProvider"])


def _method_module(model: nn.Module, method: str) -> nn.Module:
    """A module whose forward is `model.<method>` (Chauffeur's `frame_features`)."""
    from torch import nn

    class Method(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.model = model

        def forward(self, x):
            return getattr(self.model, method)(x)

    return Method()


class OnnxNetwork:
    """`module` exported in memory and run on onnxruntime (one thread): an array batch -> its output array.

    `method` names the function of `module` to export (default: forward). The export is checked on `example`
    (a batch, batch axis first; cast to float32 unless it is uint8): DataError when it fails or disagrees with
    torch.
    """

    def __init__(self, module: nn.Module, example: np.ndarray, *, method: str | None = None, label: str = "model",
                 threads: int = 1) -> None:
        resolve_runtime("onnx")
        import torch

        # eval, wrapper included: the exporter restores the wrapper's training flag on the whole tree afterwards
        target = (_method_module(module, method) if method else module).eval()
        example = np.ascontiguousarray(example if example.dtype == np.uint8 else example.astype(np.float32))
        x = torch.from_numpy(example)
        buffer = io.BytesIO()
        try:
            with torch.no_grad(), warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # constant-folding notes on Chauffeur's padding
                export_onnx(target, x, buffer, input_name="x", output_name="y")
            self.session = ort_session(buffer.getvalue(), threads=threads)
        except DataError:
            raise
        except Exception as exc:  # torch's exporter and onnxruntime raise many kinds
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise DataError(f"{label}: its network cannot run on onnxruntime ({type(exc).__name__}: {first}); "
                            "use the runtime 'torch'") from None
        with torch.inference_mode():
            expected = target(x).detach().float().numpy()
        got = self(example)
        if got.shape != expected.shape or not np.allclose(got, expected, rtol=RTOL, atol=ATOL):
            diff = np.abs(got - expected).max() if got.shape == expected.shape else f"shape {got.shape}"
            raise DataError(f"{label}: the ONNX export does not reproduce torch (max difference {diff}); "
                            "use the runtime 'torch'")

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """The network's output for a batch like `example`."""
        return self.session.run(None, {"x": np.ascontiguousarray(x)})[0]
