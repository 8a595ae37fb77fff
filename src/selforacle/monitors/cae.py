"""CAE: convolutional autoencoder that downsamples early (strided convolutions) so it stays cheap on a CPU."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional

from selforacle.monitors.reconstructor import AroundMean, ReconstructorMonitor


def conv_encoder(channels: tuple[int, ...]) -> nn.Sequential:
    """Strided 3x3 conv + BN + ReLU blocks, each halving height and width."""
    layers: list[nn.Module] = []
    width = 3
    for c in channels:
        layers += [nn.Conv2d(width, c, 3, stride=2, padding=1), nn.BatchNorm2d(c), nn.ReLU()]
        width = c
    return nn.Sequential(*layers)


def conv_decoder(channels: tuple[int, ...]) -> nn.Sequential:
    """Mirror of `conv_encoder`: transposed convs doubling height and width, RGB logits (see AroundMean)."""
    layers: list[nn.Module] = []
    rev = tuple(reversed(channels))
    for c_in, c_out in zip(rev, rev[1:], strict=False):
        layers += [nn.ConvTranspose2d(c_in, c_out, 4, stride=2, padding=1), nn.BatchNorm2d(c_out), nn.ReLU()]
    layers += [nn.ConvTranspose2d(rev[-1], 3, 4, stride=2, padding=1)]
    return nn.Sequential(*layers)


class CAE(ReconstructorMonitor):
    """Single-image convolutional autoencoder (80x160 -> 10x20 feature maps -> 80x160)."""

    kind = "cae"

    def __init__(self, *, channels: tuple[int, ...] = (16, 32, 16), **kwargs) -> None:
        super().__init__(**kwargs)
        self.channels = channels

    def build_network(self) -> nn.Module:
        channels = tuple(int(c) for c in self.channels)
        return nn.Sequential(conv_encoder(channels), conv_decoder(channels), AroundMean(self.image_shape))

    def latent_code(self, x: torch.Tensor) -> torch.Tensor:
        """The encoder's feature maps, 2x2 average-pooled (16 x 5 x 10 = 800 values at the defaults)."""
        return functional.avg_pool2d(self.net_[0](x), 2).flatten(1)
