"""VAE: variational autoencoder (Dense 512 -> latent -> Dense 512 -> 38400) trained with its KL term.

The original Keras code left the KL term out (making it a plain autoencoder with a noisy bottleneck). Here the
loss is the per-pixel squared error plus `beta` times the KL divergence per pixel, the ELBO of a Gaussian
decoder. Scoring reconstructs from the mean of the latent code, so it is deterministic.
"""

from __future__ import annotations

import torch
from torch import nn

from selforacle.monitors.reconstructor import AroundMean, ReconstructorMonitor, per_frame_mse


class VAENet(nn.Module):
    """Encoder to (mu, log-variance), reparameterised sample, decoder to pixels in [0, 1]."""

    def __init__(self, shape: tuple[int, int, int], hidden: int, latent: int) -> None:
        super().__init__()
        input_dim = shape[0] * shape[1] * shape[2]
        self.encoder = nn.Sequential(nn.Flatten(), nn.Linear(input_dim, hidden), nn.ReLU())
        self.mu = nn.Linear(hidden, latent)
        self.log_var = nn.Linear(hidden, latent)
        self.decoder = nn.Sequential(nn.Linear(latent, hidden), nn.ReLU(), nn.Linear(hidden, input_dim),
                                     AroundMean(shape))

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.encoder(x)
        return self.mu(h), self.log_var(h).clamp(-10.0, 10.0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        mu, _ = self.encode(x)
        return self.decoder(mu)


class VAE(ReconstructorMonitor):
    """Single-image variational autoencoder."""

    kind = "vae"

    def __init__(self, *, hidden: int = 512, latent: int = 16, beta: float = 1.0, **kwargs) -> None:
        super().__init__(**kwargs)
        self.hidden = hidden
        self.latent = latent
        self.beta = beta

    def build_network(self) -> nn.Module:
        return VAENet(self.image_shape, self.hidden, self.latent)

    def latent_code(self, x: torch.Tensor) -> torch.Tensor:
        """The mean of the latent code."""
        return self.net_.encode(x)[0]  # type: ignore[operator]

    def training_loss(self, x: torch.Tensor) -> torch.Tensor:
        net: VAENet = self.net_  # type: ignore[assignment]
        mu, log_var = net.encode(x)
        z = mu + torch.randn_like(mu) * torch.exp(0.5 * log_var)
        recon = per_frame_mse(net.decoder(z).view_as(x), x)
        kl = -0.5 * torch.sum(1 + log_var - mu.pow(2) - log_var.exp(), dim=1)
        return (recon + self.beta * kl / self.input_dim).mean()
