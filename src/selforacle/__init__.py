"""SelfOracle: misbehaviour prediction for DNN-driven cars from autoencoder reconstruction errors.

`selforacle.Monitor` is the detector API (fit / decision_function / predict on raw frames); it is imported on
first use, so `import selforacle` stays light.
"""

from __future__ import annotations

from typing import Any

from selforacle.version import __version__

__all__ = ["Monitor", "__version__"]


def __getattr__(name: str) -> Any:
    if name == "Monitor":
        from selforacle.detector import Monitor

        return Monitor
    raise AttributeError(f"module 'selforacle' has no attribute {name!r}")
