"""`selforacle.Monitor`: the detector-style (PyOD / scikit-learn) face of every monitor kind.

    from selforacle import Monitor
    monitor = Monitor("sae", epochs=8).fit(frames)          # raw RGB uint8 frames, (N, H, W, 3), any size
    errors = monitor.decision_function(frames)             # per-frame reconstruction errors
    alarms = monitor.predict(frames, epsilon=0.05)          # filtered alarms: causal mean of k errors > theta

It wraps a `selforacle.monitors.base.Monitor` of the registry (built-in or plugin kinds) and does what the
low-level API leaves to the caller: the preprocessing of raw frames, the time-aware filter and the choice of the
device. Frames of another size than the Udacity camera's 160x320 are first resized to it, so that the crop
removes the same share of sky and hood.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from typing import Any

import numpy as np

from selforacle.errors import DataError
from selforacle.filters import causal_mean

#: The camera frame size the monitors' crop is defined for (Udacity's centre camera).
CAMERA_SHAPE = (160, 320)


def resolve_device(device: str | None):
    """'cpu', 'cuda', 'cuda:N' or 'auto' (CUDA when available) -> torch.device; DataError when CUDA is missing."""
    import torch

    name = (device or "cpu").strip().lower()
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    try:
        dev = torch.device(name)
    except RuntimeError:
        raise DataError(f"unknown device {device!r}: use 'cpu', 'cuda', 'cuda:N' or 'auto'") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise DataError(f"device {device!r} was requested, but this torch ({torch.__version__}, CUDA "
                        f"{torch.version.cuda or 'not built in'}) sees no CUDA GPU; install a CUDA build of torch "
                        "(see the README) or use device='cpu'")
    if dev.type not in ("cpu", "cuda"):
        raise DataError(f"device {device!r} is not supported: use 'cpu', 'cuda', 'cuda:N' or 'auto'")
    return dev


def place_on(monitor: Any, dev) -> None:
    """Run a reconstructor's network on `dev` (batches are moved there, errors come back to the CPU)."""
    from selforacle.monitors.export import single_image_reconstructor

    if dev.type == "cpu":
        return
    if not single_image_reconstructor(monitor):
        raise DataError(f"device {dev} is supported for single-image reconstructors (sae, dae, cae, vae and "
                        f"plugins built on them); kind {monitor.kind!r} runs on the CPU only: use device='cpu'")
    build, reconstruct = monitor.build_network, monitor.reconstruct
    monitor.build_network = lambda: build().to(dev)
    monitor.reconstruct = lambda x: reconstruct(x.to(dev)).cpu()
    if hasattr(monitor, "net_"):
        monitor.net_.to(dev)


def to_camera_size(frame: np.ndarray) -> np.ndarray:
    """An RGB uint8 frame at the camera's 160x320 (resized with area interpolation when it has another size)."""
    import cv2

    frame = np.asarray(frame)
    if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
        raise DataError(f"expected RGB uint8 frames of shape (H, W, 3), got {frame.dtype} {frame.shape}")
    if frame.shape[:2] == CAMERA_SHAPE:
        return frame
    return cv2.resize(frame, CAMERA_SHAPE[::-1], interpolation=cv2.INTER_AREA)


class Monitor:
    """A misbehaviour detector on raw camera frames.

    Parameters
    ----------
    kind : monitor kind from `selforacle.monitors.kinds()` ('sae', 'dae', 'cae', 'vae', 'lstm', 'deeproad' or a
        plugin's).
    epsilon : default false-alarm rate of `predict` (the threshold is the gamma's 1 - epsilon quantile).
    device : 'cpu' (default), 'cuda', 'cuda:N' or 'auto' (CUDA when available).
    **params : the kind's constructor parameters (epochs, batch_size, seed, filter_k, ...).
    """

    def __init__(self, kind: str = "sae", *, epsilon: float = 0.05, device: str = "cpu", **params: Any) -> None:
        self.kind = kind
        self.epsilon = epsilon
        self.device = device
        self._params = dict(params)
        self._build()

    def _build(self, fitted: Any = None) -> None:
        from selforacle.monitors import make

        self.monitor_ = fitted if fitted is not None else make(self.kind, **self._params)
        self.device_ = resolve_device(self.device)
        place_on(self.monitor_, self.device_)

    # -- scikit-learn parameters ------------------------------------------------------------------------
    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """kind, epsilon, device and the wrapped monitor's constructor parameters."""
        return {"kind": self.kind, "epsilon": self.epsilon, "device": self.device, **self.monitor_.get_params()}

    def set_params(self, **params: Any) -> Monitor:
        """Change parameters; anything but epsilon rebuilds the (unfitted) monitor, as scikit-learn's clone does."""
        unknown = set(params) - set(self.get_params())
        if unknown:
            raise DataError(f"unknown parameter(s) {', '.join(sorted(unknown))} for a {self.kind} monitor")
        self.epsilon = params.pop("epsilon", self.epsilon)
        if params:
            self.kind = params.pop("kind", self.kind)
            self.device = params.pop("device", self.device)
            self._params.update(params)
            self._build()
        return self

    # -- frames -----------------------------------------------------------------------------------------
    def prepare(self, frames: Iterable[np.ndarray]) -> np.ndarray:
        """Raw RGB uint8 frames (any size) -> the wrapped monitor's prepared frames (N, h, w, 3)."""
        prepared = [self.monitor_.preprocess(to_camera_size(f)) for f in frames]
        if not prepared:
            raise DataError("no frames given")
        return np.stack(prepared)

    def fit(self, frames: Iterable[np.ndarray], groups: np.ndarray | None = None, *,
            progress: bool = False) -> Monitor:
        """Train on nominal raw frames (`groups`: each frame's run) and fit the threshold; returns self."""
        self.monitor_.fit(self.prepare(frames), groups, progress=progress)
        return self

    def decision_function(self, frames: Iterable[np.ndarray], groups: np.ndarray | None = None) -> np.ndarray:
        """Per-frame errors (higher: more anomalous; NaN where a frame cannot be scored, e.g. an LSTM's first)."""
        return self.monitor_.score(self.prepare(frames), groups)

    def threshold(self, epsilon: float | None = None) -> float:
        """theta at false-alarm rate epsilon (default: the monitor's epsilon)."""
        return self.monitor_.threshold(self.epsilon if epsilon is None else epsilon)

    def filtered(self, errors: np.ndarray, groups: np.ndarray | None = None) -> np.ndarray:
        """The time-aware filter over errors: causal mean of the last filter_k_ errors, restarted per group."""
        errors = np.asarray(errors, dtype=np.float64)
        if groups is None:
            return causal_mean(errors, self.filter_k_)
        groups = np.asarray(groups)
        out = np.full(len(errors), np.nan)
        for g in np.unique(groups):
            idx = np.flatnonzero(groups == g)
            out[idx] = causal_mean(errors[idx], self.filter_k_)
        return out

    def predict(self, frames: Iterable[np.ndarray], epsilon: float | None = None,
                groups: np.ndarray | None = None) -> np.ndarray:
        """Alarms (bool per frame): the filtered error exceeds theta(epsilon); frames in order, one run per group."""
        theta = self.threshold(epsilon)
        score = self.filtered(self.decision_function(frames, groups), groups)
        return np.nan_to_num(score, nan=-np.inf) > theta

    # -- fitted state -----------------------------------------------------------------------------------
    @property
    def filter_k_(self) -> int:
        return int(self.monitor_.filter_k_)

    @property
    def thresholds_(self) -> dict[float, float]:
        return dict(self.monitor_.thresholds_)

    def save(self, path: str | os.PathLike) -> None:
        """Write the monitor file (the same file `selforacle monitor train` writes)."""
        self.monitor_.save(path)

    @classmethod
    def load(cls, path: str | os.PathLike, *, epsilon: float = 0.05, device: str = "cpu") -> Monitor:
        """A fitted detector from a monitor file (loaded safely: no code in it runs)."""
        from selforacle.monitors import load_monitor

        fitted = load_monitor(path)
        self = cls.__new__(cls)
        self.kind, self.epsilon, self.device = fitted.kind, epsilon, device
        self._params = fitted.get_params()
        self._build(fitted)
        return self

    def __repr__(self) -> str:
        return f"Monitor({self.kind!r}, epsilon={self.epsilon}, device={self.device!r})"
