"""SAE: the simple autoencoder, one dense hidden layer (Dense 64 ReLU -> Dense 38400 sigmoid)."""

from __future__ import annotations

import torch
from torch import nn

from selforacle.monitors.reconstructor import ReconstructorMonitor, dense_autoencoder, dense_latent


class SAE(ReconstructorMonitor):
    """Single-image dense autoencoder with one hidden layer of `hidden` units."""

    kind = "sae"

    def __init__(self, *, hidden: int = 64, **kwargs) -> None:
        super().__init__(**kwargs)
        self.hidden = hidden

    def build_network(self) -> nn.Module:
        return dense_autoencoder(self.image_shape, [self.hidden])

    def latent_code(self, x: torch.Tensor) -> torch.Tensor:
        return dense_latent(self.net_, [self.hidden], x)
