"""ThirdEye's attention monitor: SmoothGrad attention maps of the driving model's steering, turned into scores.

Stocco et al. (ASE 2022). The map of a frame is SmoothGrad of Captum's `Saliency` (|d steering / d pixel|),
as Captum's `NoiseTunnel` "smoothgrad" computes it: the mean over `smoothgrad_samples` copies of the input with
Gaussian noise of standard deviation `noise` x the pixel range (255), averaged over the 3 channels (66x200
values). Two scores:

- `map_score="mean"` (`--score mean`): the mean of the map;
- `map_score="derivative"` (`--score derivative`): the mean absolute difference between the maps of the frame and of the frame before it
  (a sequence score: the first frame of each run is not scored; with a stride each scored frame's predecessor
  is mapped too).

For Chauffeur the map is taken for the newest frame of its window; the features of the frames before it are
held fixed. Each frame's noise is drawn from its own generator, seeded by the monitor's seed and the frame's
pixels (`whitebox.frame_seed`), so a frame's map is the same in any batch and online, where it is mapped alone.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from selforacle.errors import DataError
from selforacle.monitors.whitebox import WhiteBoxMonitor, frame_seed, to_tensor
from selforacle.sdc.models import Chauffeur

SCORES = ("mean", "derivative")
#: Noisy copies per backward pass (bounds memory).
COPIES_PER_PASS = 128


class _CurrentFrame(nn.Module):
    """Chauffeur's steering as a function of its newest frame, the previous frames' features given."""

    def __init__(self, model: Chauffeur) -> None:
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor, previous: torch.Tensor) -> torch.Tensor:
        current = self.model.frame_features(x).unsqueeze(1)
        return self.model.head(torch.cat([previous, current], dim=1))[:, -1]


class Attention(WhiteBoxMonitor):
    """SmoothGrad attention of the steering output; score 'mean' of the map or its 'derivative' over time."""

    kind = "attention"

    def __init__(self, *, map_score: str = "mean", smoothgrad_samples: int = 16, noise: float = 0.1,
                 **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.map_score = map_score
        self.smoothgrad_samples = smoothgrad_samples
        self.noise = noise

    @property
    def extra_context(self) -> int:  # type: ignore[override]
        return 1 if self.map_score == "derivative" else 0

    @property
    def item_batch(self) -> int:  # type: ignore[override]
        return max(1, COPIES_PER_PASS // int(self.smoothgrad_samples))

    @property
    def display_name(self) -> str:
        return "ATTENTION" if self.map_score == "mean" else "ATTENTION-DERIVATIVE"

    def _check_params(self) -> None:
        super()._check_params()
        if self.map_score not in SCORES:
            raise DataError(f"attention score must be one of {', '.join(SCORES)}, got {self.map_score!r}")
        if int(self.smoothgrad_samples) < 1 or not float(self.noise) >= 0:
            raise DataError(f"smoothgrad_samples must be >= 1 and noise >= 0, got {self.smoothgrad_samples}, "
                            f"{self.noise}")

    def maps(self, frames: np.ndarray, idx: np.ndarray) -> torch.Tensor:
        """SmoothGrad maps (len(idx), H, W) of the frames at `idx` (each with its Chauffeur context)."""
        from captum.attr import Saliency

        model = self.driver.model
        samples = int(self.smoothgrad_samples)
        x = to_tensor(frames[idx])
        noise = torch.cat([torch.randn((samples, *x.shape[1:]),
                                       generator=torch.Generator().manual_seed(frame_seed(self.seed, frames[i])))
                           for i in idx]) * (float(self.noise) * 255.0)
        noisy = (x.repeat_interleave(samples, dim=0) + noise).requires_grad_(True)  # each frame's samples side by side
        kwargs: dict[str, Any] = {}
        if isinstance(model, Chauffeur):
            length = self.driver.sequence_length
            with torch.no_grad():
                previous = idx[:, None] + np.arange(-(length - 1), 0)[None, :]
                feats = model.frame_features(to_tensor(frames[previous.ravel()]))
            forward: nn.Module = _CurrentFrame(model)
            kwargs["additional_forward_args"] = (
                feats.reshape(len(idx), length - 1, -1).repeat_interleave(samples, dim=0),)
        else:
            forward = model
        attr = Saliency(forward).attribute(noisy, abs=True, **kwargs)
        return attr.detach().reshape(len(idx), samples, *x.shape[1:]).mean(dim=1).mean(dim=1)

    def _score_items(self, frames: np.ndarray, idx: np.ndarray) -> np.ndarray:
        if self.map_score == "mean":
            return self.maps(frames, idx).flatten(1).mean(dim=1).double().numpy()
        both = np.unique(np.concatenate([idx - 1, idx]))
        maps = self.maps(frames, both)
        pos = np.searchsorted(both, idx)
        return (maps[pos] - maps[pos - 1]).abs().flatten(1).mean(dim=1).double().numpy()
