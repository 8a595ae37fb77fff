"""Common training and scoring of PyTorch reconstructors: by default the error is d(x, x'), the mean squared pixel error.

Single-image reconstructors only define their network (`build_network`) and their latent code (`latent`);
sequence-based ones (LSTM) also override how batches are formed. Prepared uint8 frames are converted to float
[0, 1] NCHW tensors batch by batch. The `scoring` and `tails` options (see `selforacle.monitors.scores`) choose
what of (x, x', latent code) becomes the score; the network is trained the same way whatever the score.
"""

from __future__ import annotations

import os
from abc import abstractmethod
from collections.abc import Iterator
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from selforacle.data.augmentation import Augmenter
from selforacle.errors import DataError
from selforacle.monitors.base import Monitor
from selforacle.monitors.scores import MEASURES, ScoreFunction, per_frame_mse
from selforacle.runtimes import channels_last

SCORE_BATCH = 256
__all__ = ["ReconstructorMonitor", "per_frame_mse", "to_tensor"]


def to_tensor(frames: np.ndarray) -> torch.Tensor:
    """uint8 (N, H, W, C) -> float32 (N, C, H, W) in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(frames)).permute(0, 3, 1, 2).float().div_(255.0)


class MeanImage(nn.Module):
    """Holds the mean training image (a buffer, saved with the weights), set once before training."""

    def __init__(self, shape: tuple[int, int, int]) -> None:
        super().__init__()
        self.register_buffer("mean", torch.full(shape, 0.5))

    def set_mean(self, mean: torch.Tensor) -> None:
        self.mean.copy_(mean)


class AroundMean(MeanImage):
    """Output layer: sigmoid(z + logit(mean image)), so an untrained network already outputs the mean image.

    Inputs are deliberately *not* centred on the mean image: that lowers the training loss (on the real lake
    recording 0.022 vs 0.034) but the near-linear autoencoder then extrapolates to darkened frames, whose
    squared error shrinks with their brightness, and night is no longer detected (SAE AUC-ROC 0.006 vs 1.000;
    benchmarks/results-monitors.md).
    """

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        logit = torch.logit(self.mean.clamp(1e-3, 1 - 1e-3))
        return torch.sigmoid(z.view(-1, *self.mean.shape) + logit)


def dense_autoencoder(shape: tuple[int, int, int], hidden: list[int]) -> nn.Sequential:
    """Flatten -> Dense(hidden[0]) ReLU -> ... -> Dense(C*H*W) -> sigmoid around the mean image."""
    input_dim = int(np.prod(shape))
    layers: list[nn.Module] = [nn.Flatten()]
    width = input_dim
    for h in hidden:
        layers += [nn.Linear(width, h), nn.ReLU()]
        width = h
    layers += [nn.Linear(width, input_dim), AroundMean(shape)]
    return nn.Sequential(*layers)


def dense_latent(net: nn.Sequential, hidden: list[int], x: torch.Tensor) -> torch.Tensor:
    """The narrowest hidden layer's pre-activations (before the ReLU, which can leave every unit at 0)."""
    narrowest = int(np.argmin(hidden))
    return net[:2 + 2 * narrowest](x)


def mean_image(frames: np.ndarray, chunk: int = 512) -> torch.Tensor:
    """Mean of uint8 (N, H, W, C) frames as a float (C, H, W) tensor in [0, 1], computed in chunks."""
    total = np.zeros(frames.shape[1:], dtype=np.float64)
    for start in range(0, len(frames), chunk):
        total += frames[start:start + chunk].sum(axis=0, dtype=np.float64)
    return torch.from_numpy(total / (255.0 * len(frames))).permute(2, 0, 1).float()


class ReconstructorMonitor(Monitor):
    """A monitor whose score is the reconstruction error of a PyTorch network (or another score option)."""

    net_: nn.Module
    #: Measures this kind can score (see selforacle.monitors.scores).
    score_measures: ClassVar[tuple[str, ...]] = MEASURES

    def __init__(self, *, scoring: str = "mse", tails: str = "upper", **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.scoring = scoring
        self.tails = tails
        self.scorer_ = ScoreFunction(scoring, tails, self.score_measures)  # validates the options

    @property
    def display_name(self) -> str:
        """Report name: the kind in capitals, with the score option when it is not the plain error (SAE-mahalanobis)."""
        if getattr(self, "_display_name", None):  # a name given by the study (e.g. SAE-TREND for a trend variant)
            return self._display_name
        suffix = "" if self.scoring == "mse" else f"-{self.scoring}"
        return self.kind.upper() + suffix + ("-2tailed" if self.tails == "both" else "")

    @display_name.setter
    def display_name(self, value: str) -> None:
        self._display_name = value

    #: The score as one fused function of prepared frames, set by `monitors.onnx_scoring` on an instance whose
    #: score is the plain per-frame MSE of a single image; None: the torch measures below.
    error_graph_: Any = None

    @property
    def input_dim(self) -> int:
        return self.height * self.width * 3

    @property
    def image_shape(self) -> tuple[int, int, int]:
        """(C, H, W) of the prepared frames as tensors."""
        return (3, self.height, self.width)

    @abstractmethod
    def build_network(self) -> nn.Module:
        """The untrained network; input (N, 3, H, W) in [0, 1]."""

    def onnx_parts(self) -> dict[str, torch.Tensor]:
        """Networks that batched scoring may run on onnxruntime (attribute path -> example input)."""
        return {"net_": torch.rand(1, *self.image_shape)}

    def reconstruct(self, x: torch.Tensor) -> torch.Tensor:
        """x' for a batch x, shaped like x."""
        return self.net_(x).view_as(x)

    @abstractmethod
    def latent_code(self, x: torch.Tensor) -> torch.Tensor:
        """The latent code (N, D) of a batch of target frames (N, C, H, W)."""

    def target(self, x: torch.Tensor) -> torch.Tensor:
        """What the network must reproduce from batch x (x itself; the last frame for sequence models)."""
        return x

    def training_loss(self, x: torch.Tensor) -> torch.Tensor:
        return per_frame_mse(self.reconstruct(x), self.target(x)).mean()

    # -- batches: single-image by default ----------------------------------------------------------------
    def training_items(self, groups: np.ndarray) -> np.ndarray:
        """Indices of the frames that are training targets."""
        return np.arange(len(groups))

    def make_batch(self, frames: np.ndarray, idx: np.ndarray, augmenter: Augmenter | None) -> torch.Tensor:
        batch = frames[idx]
        if augmenter is not None:
            batch = augmenter.batch(batch)
        return to_tensor(batch)

    def _fit(self, frames: np.ndarray, groups: np.ndarray, progress: bool) -> dict[str, Any]:
        self.net_ = self.build_network()
        mean = mean_image(frames)
        for module in self.net_.modules():
            if isinstance(module, MeanImage):
                module.set_mean(mean)
        # fused: one kernel per step instead of six passes over the weights (177 vs 306 ms per SAE step here)
        optimiser = torch.optim.Adam(self.net_.parameters(), lr=self.learning_rate, fused=True)
        items = self.training_items(groups)
        if len(items) == 0:
            longest = int(np.unique(groups, return_counts=True)[1].max())
            raise DataError(f"no training items: {self.kind} needs a recording with more than {self.context_frames}"
                            f" training frames after the calibration split; the longest has {longest}")
        rng = np.random.default_rng(self.seed)
        augmenter = (Augmenter(p=0.6, seed=self.seed, photometric=bool(self.photometric_augment))
                     if self.augment else None)
        # samples_per_epoch bounds the cost of an epoch on large data: each epoch draws that many items afresh
        per_epoch = len(items) if self.samples_per_epoch is None else min(len(items), int(self.samples_per_epoch))
        n_batches = int(np.ceil(per_epoch / self.batch_size))
        losses: list[float] = []
        bar = tqdm(total=self.epochs * n_batches, desc=f"train {self.kind}", unit="batch", disable=not progress)
        self.net_.train()
        with channels_last(self.net_):
            for epoch in range(self.epochs):
                order = rng.permutation(items)[:per_epoch]
                total = 0.0
                for b in range(n_batches):
                    idx = order[b * self.batch_size:(b + 1) * self.batch_size]
                    loss = self.training_loss(self.make_batch(frames, idx, augmenter))
                    optimiser.zero_grad()
                    loss.backward()
                    optimiser.step()
                    total += float(loss.detach()) * len(idx)
                    bar.update(1)
                losses.append(total / per_epoch)
                bar.set_postfix(epoch=epoch + 1, loss=f"{losses[-1]:.5f}")
        bar.close()
        self.net_.eval()
        return {"epochs": self.epochs, "samples_per_epoch": per_epoch, "loss_per_epoch": losses, "augmented": bool(self.augment)}

    def _batches(self, frames: np.ndarray, groups: np.ndarray,
                 with_latent: bool) -> Iterator[tuple[np.ndarray, torch.Tensor, torch.Tensor, torch.Tensor | None]]:
        """(frame indices, targets x, reconstructions x', latent codes of x or None) over scoring batches."""
        items = self.training_items(groups)
        for start in range(0, len(items), SCORE_BATCH):
            idx = items[start:start + SCORE_BATCH]
            batch = self.make_batch(frames, idx, None)
            x = self.target(batch)
            yield idx, x, self.reconstruct(batch), self.latent_code(x) if with_latent else None

    @torch.inference_mode()
    def _measures(self, frames: np.ndarray, groups: np.ndarray) -> dict[str, np.ndarray]:
        """Each of the score's measures per frame (NaN where a frame cannot be scored)."""
        out = {name: np.full(len(frames), np.nan) for name in self.scorer_.measures}
        for idx, x, y, z in self._batches(frames, groups, self.scorer_.needs_latent):
            for name, values in self.scorer_.measure(x, y, z).items():
                out[name][idx] = values
        return out

    def _score(self, frames: np.ndarray, groups: np.ndarray) -> np.ndarray:
        if self.error_graph_ is not None:
            return np.concatenate([self.error_graph_(frames[start:start + SCORE_BATCH])
                                   for start in range(0, len(frames), SCORE_BATCH)] or [np.zeros(0)])
        return self.scorer_.combine(self._measures(frames, groups))

    @torch.inference_mode()
    def _fit_score(self, train_frames: np.ndarray, train_groups: np.ndarray, cal_frames: np.ndarray,
                   cal_groups: np.ndarray) -> None:
        """The latent density on the training frames' codes, the measures' reference gammas on the calibration split."""
        self.scorer_ = ScoreFunction(self.scoring, self.tails, self.score_measures)
        if self.scorer_.needs_latent:
            codes = [z for _, _, _, z in self._batches(train_frames, train_groups, True)]
            self.scorer_.fit_density(torch.cat(codes).double().numpy(), self.seed)
        if not self.scorer_.is_raw:
            self.scorer_.fit_references(self._measures(cal_frames, cal_groups))

    def _state_dict(self) -> dict[str, Any]:
        return {"net": self.net_.state_dict(), "score": self.scorer_.to_state()}

    def _check_state(self, path: str | os.PathLike, state: dict[str, Any]) -> None:
        """The stored network's tensors must be those these parameters build (checked on the meta device)."""
        from selforacle.filecheck import check_tensors, meta_state_dict

        check_tensors(path, "state.net", state.get("net"), meta_state_dict(self.build_network),
                      what=f"kind {self.kind!r} network")

    def _load_state_dict(self, state: dict[str, Any]) -> None:
        self.net_ = self.build_network()
        self.net_.load_state_dict(state["net"])
        self.net_.eval()
        self.scorer_ = ScoreFunction(self.scoring, self.tails, self.score_measures)
        self.scorer_.load_state(state.get("score"))  # files from before the score options: plain error
