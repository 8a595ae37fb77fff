"""White-box monitors: scores from inside the driving model (its uncertainty, its attention), not from the frame.

Shared by `mcdropout`, `ensemble` and `attention`: the driving model (a name with shipped weights, or a model
file) is loaded once, its weights are hashed (SHA-256 of the state dict) and embedded in the monitor file, so a
monitor file is self-contained and `check_driving_model` can refuse a run driven by another model. Frames are
the driving model's own input (66x200 YUV crops, `DrivingPreprocessing`).

Chauffeur is a sequence model: a frame's steering depends on the features of its `sequence_length - 1`
predecessors, so those first frames of each run are not scored (NaN), as the LSTM monitor's first frames.
`score_stride` N scores only every N-th frame of each run (the others NaN; the filter carries the scored ones).
"""

from __future__ import annotations

import hashlib
import json
import os
import zlib
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from selforacle.errors import DataError
from selforacle.monitors.base import Monitor
from selforacle.monitors.calibration import stride_mask
from selforacle.monitors.streams import FrameStream
from selforacle.sdc.model_input import DrivingPreprocessing, to_tensor_layout
from selforacle.sdc.models import Chauffeur, build_model

#: Scored frames per batch (white-box scores cost a few forward passes per frame).
ITEM_BATCH = 32
DROPOUT_TYPES = (nn.Dropout, nn.Dropout2d)


def weights_hash(state_dict: dict[str, torch.Tensor]) -> str:
    """SHA-256 over the sorted parameter names, shapes and bytes: equal only for the same weights."""
    h = hashlib.sha256()
    for name in sorted(state_dict):
        t = state_dict[name].detach().cpu().contiguous()
        h.update(name.encode())
        h.update(str(tuple(t.shape)).encode())
        h.update(t.numpy().tobytes())
    return h.hexdigest()


@dataclass
class Driver:
    """A loaded driving model: its name, hyperparameters, preprocessing, weights hash and the network (eval mode)."""

    name: str
    params: dict[str, Any]
    preprocessing: DrivingPreprocessing
    hash: str
    model: nn.Module

    @property
    def sequence_length(self) -> int:
        return int(getattr(self.model, "sequence_length", 1)) if isinstance(self.model, Chauffeur) else 1

    def to_state(self) -> dict[str, Any]:
        return {"name": self.name, "params": dict(self.params), "preprocessing": self.preprocessing.to_dict(),
                "hash": self.hash, "state_dict": {k: v.detach().clone() for k, v in self.model.state_dict().items()}}

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> Driver:
        model = build_model(state["name"], **state["params"])
        model.load_state_dict(state["state_dict"])
        digest = weights_hash(model.state_dict())
        if digest != state["hash"]:
            raise DataError("the driving model embedded in this monitor file does not match its recorded hash")
        return cls(state["name"], dict(state["params"]), DrivingPreprocessing.from_dict(state["preprocessing"]),
                   digest, model.eval())


def load_driver(spec: str) -> Driver:
    """The driving model `spec` names: 'dave2' | 'epoch' | 'chauffeur' (shipped weights) or a model file."""
    from selforacle.sdc.agent import load_agent

    agent = load_agent(spec)
    model = agent.model.eval()
    return Driver(agent.name, model.get_params(), agent.preprocessing, weights_hash(model.state_dict()), model)


def frame_seed(seed: int, frame: np.ndarray) -> int:
    """The seed of one scored frame's random draws (MC-Dropout's masks, SmoothGrad's noise): the monitor's seed
    and the frame's prepared pixels, so a frame draws the same whatever batch it is scored in, offline or online
    (where it is scored alone), and a run's scores do not depend on how it is batched or strided."""
    return (int(seed) % 2**31) * 2**32 + zlib.crc32(np.ascontiguousarray(frame).tobytes())


def frame_layers(model: nn.Module) -> list[nn.Module]:
    """The per-frame path of a driving model as one list of layers: the steering (DAVE-2, Epoch) or the
    per-frame features (Chauffeur, whose LSTM head then runs over a window of them)."""
    if isinstance(model, Chauffeur):
        return list(model.cnn)
    return [*model.features, *model.head]


def scale(x: torch.Tensor) -> torch.Tensor:
    """Raw YUV pixels [0, 255] -> [-1, 1], as every driving model does first."""
    return x / 127.5 - 1.0


def to_tensor(frames: np.ndarray) -> torch.Tensor:
    """Prepared uint8 YUV frames (N, H, W, 3) -> float32 (N, 3, H, W), unscaled."""
    return torch.from_numpy(to_tensor_layout(np.asarray(frames)))


def run_layers(layers: list[nn.Module], h: torch.Tensor) -> torch.Tensor:
    for layer in layers:
        h = layer(h)
    return h


class dropout_on:
    """Context manager: the given dropout layers sample masks (train mode) inside the block, eval mode after."""

    def __init__(self, layers: list[nn.Module]) -> None:
        self.layers = [m for m in layers if isinstance(m, DROPOUT_TYPES)]

    def __enter__(self) -> None:
        for m in self.layers:
            m.train()

    def __exit__(self, *exc: object) -> None:
        for m in self.layers:
            m.eval()


class WhiteBoxMonitor(Monitor):
    """Base of the monitors that look inside a driving model; subclasses define `_score_items`."""

    driver_: Driver
    watches_driving_model = True

    def __init__(self, *, driving_model: str = "dave2", score_stride: int = 1, **kwargs: Any) -> None:
        kwargs.setdefault("epochs", 1)
        kwargs.setdefault("augment", False)
        super().__init__(**kwargs)
        self.driving_model = driving_model
        self.score_stride = score_stride

    # -- the driving model ---------------------------------------------------------------------------------
    @property
    def driver(self) -> Driver:
        """The driving model (loaded from `driving_model` on first use, or from the monitor file)."""
        if getattr(self, "driver_", None) is None:
            self.driver_ = load_driver(str(self.driving_model))
        return self.driver_

    @property
    def preprocessing(self) -> DrivingPreprocessing:  # type: ignore[override]
        return self.driver.preprocessing

    def check_driving_model(self, spec: str) -> None:
        """DataError unless `spec` ('dave2', ... or a model file) is the very model (same weights) this monitor uses."""
        other = load_driver(str(spec))
        mine = self.driver
        if other.name != mine.name or other.hash != mine.hash:
            raise DataError(f"this {self.kind} monitor was made for driving model {mine.name} (weights "
                            f"{mine.hash[:12]}), not {other.name} (weights {other.hash[:12]}): train one for {spec}")

    def check_recording(self, folder: str | os.PathLike) -> None:
        """DataError when the recording's run.json names another driving model than this monitor's."""
        marker = Path(folder) / "run.json"
        if not marker.is_file():
            return
        try:
            named = json.loads(marker.read_text()).get("model")
        except (OSError, ValueError):
            return
        if isinstance(named, str) and named != self.driver.name:
            raise DataError(f"{folder} was driven by {named}; this {self.kind} monitor watches {self.driver.name}: "
                            f"score it with a {self.kind} monitor of {named}")

    @property
    def context_frames(self) -> int:  # type: ignore[override]
        """Predecessors a frame needs in its run: Chauffeur's window (plus the previous frame for derivatives)."""
        return self.driver.sequence_length - 1 + self.extra_context

    #: Further predecessors a kind needs (the attention derivative compares a frame with the one before).
    extra_context: int = 0

    # -- scoring ---------------------------------------------------------------------------------------------
    def scored_items(self, groups: np.ndarray) -> np.ndarray:
        """Indices scored: every score_stride-th frame of each run that has its context within the run."""
        groups = np.asarray(groups)
        ctx = self.context_frames
        mask = stride_mask(groups, int(self.score_stride))
        if ctx:
            idx = np.arange(len(groups))
            ok = idx >= ctx
            ok[ctx:] &= groups[:-ctx] == groups[ctx:]
            mask &= ok
        return np.flatnonzero(mask)

    def score_mask(self, groups: np.ndarray) -> np.ndarray:
        """The frames scoring reads: each scored item (`scored_items`) and the `context_frames` before it, so a
        study decodes and prepares a twelfth to a sixtieth of a run's frames at the study's strides."""
        idx = self.scored_items(groups)
        mask = np.zeros(len(groups), dtype=bool)
        for back in range(self.context_frames + 1):
            mask[idx - back] = True
        return mask

    def score_selected(self, frames: np.ndarray, groups: np.ndarray | None = None) -> np.ndarray:
        raise NotImplementedError("a white-box kind's scored frames read their predecessors: use score_rows")

    def score_rows(self, frames: np.ndarray, rows: np.ndarray, groups: np.ndarray) -> np.ndarray:
        """`score` of the run, given its frames at `rows` (`score_mask`): they are put at their rows of a
        run-sized array whose other frames scoring never reads (np.zeros leaves their memory unallocated)."""
        full = np.zeros((len(groups), *np.shape(frames)[1:]), dtype=np.asarray(frames).dtype)
        full[rows] = frames
        return self.score(full, groups)

    def windows(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(frames needed, (len(idx), L) positions into them): each item's window of L = sequence_length frames."""
        length = self.driver.sequence_length
        full = idx[:, None] + np.arange(-(length - 1), 1)[None, :]
        needed, inverse = np.unique(full, return_inverse=True)
        return needed, inverse.reshape(full.shape)

    def steering_from(self, model: nn.Module, per_frame: torch.Tensor, window: np.ndarray) -> torch.Tensor:
        """Per-frame outputs (..., F, [384]) -> steering of each window's last frame (..., B)."""
        if isinstance(model, Chauffeur):
            lead = per_frame.shape[:-2]
            feats = per_frame[..., torch.from_numpy(window), :]  # (..., B, L, 384)
            steer = model.head(feats.reshape(-1, *feats.shape[-2:]))[:, -1]
            return steer.reshape(*lead, len(window))
        return per_frame[..., torch.from_numpy(window[:, -1])]

    def _score(self, frames: np.ndarray, groups: np.ndarray) -> np.ndarray:
        out = np.full(len(frames), np.nan)
        items = self.scored_items(groups)
        for start in range(0, len(items), self.item_batch):
            idx = items[start:start + self.item_batch]
            out[idx] = self._score_items(frames, idx)
        return out

    #: Items per batch (kinds with many passes per item lower it to bound memory).
    item_batch: int = ITEM_BATCH

    def _score_items(self, frames: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """Scores of the frames at `idx` (each has its context in `frames`)."""
        raise NotImplementedError

    def _fit(self, frames: np.ndarray, groups: np.ndarray, progress: bool) -> dict[str, Any]:
        d = self.driver
        return {"driving_model": d.name, "driving_model_hash": d.hash, "score_stride": int(self.score_stride)}

    def _state_dict(self) -> dict[str, Any]:
        return {"driver": self.driver.to_state()}

    def _load_state_dict(self, state: dict[str, Any]) -> None:
        self.driver_ = Driver.from_state(state["driver"])

    #: Online, score every `online_stride`-th frame from the stream's start (1: every frame); the closed-loop
    #: study sets it to `score_stride`, so that the oracle sees what the study's offline scoring scored.
    online_stride: int = 1

    def match_offline_stride(self) -> None:
        """Online, score the frames that offline scoring scores: every `score_stride`-th from the stream's start."""
        self.online_stride = int(self.score_stride)

    def _stream(self) -> FrameStream:
        return ContextStream(self, stride=int(self.online_stride))

    def info(self) -> dict[str, Any]:
        details = super().info()
        details["driving_model"] = {"name": self.driver.name, "sha256": self.driver.hash}
        return details


class ContextStream(FrameStream):
    """Online white-box scoring: keeps the last `context_frames` prepared frames and scores the newest, on every
    `stride`-th frame from the stream's start (the others None, as `scored_items` leaves them NaN offline)."""

    def __init__(self, monitor: WhiteBoxMonitor, stride: int = 1) -> None:
        super().__init__(monitor)
        self.history: deque[np.ndarray] = deque(maxlen=monitor.context_frames + 1)
        self.stride = max(1, int(stride))
        self.position = -1

    def push(self, frame: np.ndarray) -> float | None:
        monitor: WhiteBoxMonitor = self.monitor  # type: ignore[assignment]
        self.history.append(monitor.preprocess(frame))
        self.position += 1
        if len(self.history) < self.history.maxlen or self.position % self.stride:
            return None
        value = float(monitor._score_items(np.stack(list(self.history)), np.array([len(self.history) - 1]))[0])
        return value if np.isfinite(value) else None


def chunked(n: int, size: int) -> Iterator[slice]:
    """Slices of range(n) in chunks of `size`."""
    return (slice(s, min(s + size, n)) for s in range(0, n, max(1, size)))
