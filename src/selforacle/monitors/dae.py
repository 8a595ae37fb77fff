"""DAE: the deep autoencoder, five dense hidden layers (256-128-64-128-256)."""

from __future__ import annotations

import torch
from torch import nn

from selforacle.monitors.reconstructor import ReconstructorMonitor, dense_autoencoder, dense_latent


class DAE(ReconstructorMonitor):
    """Single-image deep dense autoencoder."""

    kind = "dae"

    def __init__(self, *, hidden: tuple[int, ...] = (256, 128, 64, 128, 256), **kwargs) -> None:
        super().__init__(**kwargs)
        self.hidden = hidden

    def build_network(self) -> nn.Module:
        return dense_autoencoder(self.image_shape, [int(h) for h in self.hidden])

    def latent_code(self, x: torch.Tensor) -> torch.Tensor:
        return dense_latent(self.net_, [int(h) for h in self.hidden], x)
