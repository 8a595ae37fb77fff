"""LSTM: a sequence-based reconstructor; the previous k frames predict the current one (paper, section 4.1).

Kept cheap on a CPU: a strided convolutional encoder turns each frame into a code, an LSTM runs over the k
codes, and a transposed-convolution decoder draws the predicted frame. The error is d(x_t, x'_t). The first k
frames of each run have no prediction (NaN: not scored). The LSTM trains without augmentation: random
per-frame augmentation would break the temporal consistency it learns.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterator

import numpy as np
import torch
from torch import nn

from selforacle.data.augmentation import Augmenter
from selforacle.monitors.cae import conv_decoder, conv_encoder
from selforacle.monitors.reconstructor import (
    SCORE_BATCH,
    AroundMean,
    ReconstructorMonitor,
    to_tensor,
)
from selforacle.monitors.streams import FrameStream


class SequenceNet(nn.Module):
    """Conv encoder per frame -> LSTM over codes -> decoder of the next frame."""

    def __init__(self, height: int, width: int, channels: tuple[int, ...], code: int, hidden: int) -> None:
        super().__init__()
        self.grid = (channels[-1], height // 2 ** len(channels), width // 2 ** len(channels))
        flat = int(np.prod(self.grid))
        shape = (3, height, width)
        self.encoder = nn.Sequential(conv_encoder(channels), nn.Flatten(), nn.Linear(flat, code), nn.ReLU())
        self.lstm = nn.LSTM(code, hidden, batch_first=True)
        self.expand = nn.Sequential(nn.Linear(hidden, flat), nn.ReLU())
        self.decoder = nn.Sequential(conv_decoder(channels), AroundMean(shape))

    def encode(self, frames: torch.Tensor) -> torch.Tensor:
        """(N, C, H, W) -> (N, code)."""
        return self.encoder(frames)

    def predict(self, codes: torch.Tensor) -> torch.Tensor:
        """(N, k, code) -> predicted next frame (N, C, H, W)."""
        out, _ = self.lstm(codes)
        return self.decoder(self.expand(out[:, -1]).view(-1, *self.grid))


class SequenceStream(FrameStream):
    """Online LSTM scoring: caches the codes of the last k frames, so each frame is encoded once."""

    def __init__(self, monitor: LSTM) -> None:
        super().__init__(monitor)
        self.codes: deque[torch.Tensor] = deque(maxlen=monitor.sequence_length)

    @torch.inference_mode()
    def push(self, frame: np.ndarray) -> float | None:
        net: SequenceNet = self.monitor.net_  # type: ignore[attr-defined]
        x = to_tensor(self.monitor.preprocess(frame)[None])
        value: float | None = None
        code = net.encode(x)
        if len(self.codes) == self.codes.maxlen:
            predicted = net.predict(torch.stack(list(self.codes), dim=1))
            scorer = self.monitor.scorer_  # type: ignore[attr-defined]
            value = float(scorer.combine(scorer.measure(x, predicted, code))[0])
        self.codes.append(code)
        return value if value is not None and math.isfinite(value) else None


class LSTM(ReconstructorMonitor):
    """Sequence-based reconstructor: k = `sequence_length` previous frames predict the current one."""

    kind = "lstm"
    trains_on_side_cameras = False  # a sequence of consecutive centre frames; side-camera frames are no sequence

    def __init__(self, *, sequence_length: int = 4, channels: tuple[int, ...] = (16, 32, 32), code: int = 128,
                 hidden: int = 128, **kwargs) -> None:
        kwargs.setdefault("augment", False)
        super().__init__(**kwargs)
        self.sequence_length = sequence_length
        self.channels = channels
        self.code = code
        self.hidden = hidden

    @property
    def context_frames(self) -> int:  # type: ignore[override]
        return int(self.sequence_length)

    def build_network(self) -> nn.Module:
        return SequenceNet(self.height, self.width, tuple(int(c) for c in self.channels), self.code, self.hidden)

    def training_items(self, groups: np.ndarray) -> np.ndarray:
        """Frames with k predecessors in the same run."""
        k = self.context_frames
        if len(groups) <= k:
            return np.zeros(0, dtype=np.int64)
        idx = np.arange(k, len(groups))
        return idx[groups[idx - k] == groups[idx]]

    def make_batch(self, frames: np.ndarray, idx: np.ndarray, augmenter: Augmenter | None) -> torch.Tensor:
        k = self.context_frames
        window = idx[:, None] + np.arange(-k, 1)[None, :]
        seq = frames[window.ravel()]
        return to_tensor(seq).view(len(idx), k + 1, *to_tensor(seq[:1]).shape[1:])

    def reconstruct(self, x: torch.Tensor) -> torch.Tensor:
        net: SequenceNet = self.net_  # type: ignore[assignment]
        n, k1 = x.shape[:2]
        codes = net.encode(x[:, :-1].flatten(0, 1)).view(n, k1 - 1, -1)
        return net.predict(codes)

    def target(self, x: torch.Tensor) -> torch.Tensor:
        return x[:, -1]

    def latent_code(self, x: torch.Tensor) -> torch.Tensor:
        """The frame's code (the encoder's output the LSTM reads)."""
        return self.net_.encode(x)  # type: ignore[operator]

    def _batches(self, frames: np.ndarray, groups: np.ndarray,
                 with_latent: bool) -> Iterator[tuple[np.ndarray, torch.Tensor, torch.Tensor, torch.Tensor | None]]:
        """Batches that encode every frame once (not k times, as one window per item would)."""
        net: SequenceNet = self.net_  # type: ignore[assignment]
        k = self.context_frames
        items = self.training_items(groups)
        for start in range(0, len(items), SCORE_BATCH):
            idx = items[start:start + SCORE_BATCH]
            first = int(idx[0]) - k
            codes = net.encode(to_tensor(frames[first:int(idx[-1]) + 1]))  # frames first .. last item
            window = (idx[:, None] - first) + np.arange(-k, 0)[None, :]
            predicted = net.predict(codes[torch.from_numpy(window)])
            yield idx, to_tensor(frames[idx]), predicted, codes[torch.from_numpy(idx - first)] if with_latent else None

    def onnx_parts(self) -> dict[str, torch.Tensor]:
        """The per-frame encoder and the decoder run on onnxruntime in batched scoring; the LSTM stays in torch."""
        net: SequenceNet = self.net_  # type: ignore[assignment]
        return {"net_.encoder": torch.rand(1, *self.image_shape), "net_.decoder": torch.rand(1, *net.grid)}

    def _stream(self) -> FrameStream:
        return SequenceStream(self)
