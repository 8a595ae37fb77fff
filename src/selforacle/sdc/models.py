"""The paper's three driving models in PyTorch: DAVE-2 (NVIDIA), Epoch and Chauffeur (CNN + LSTM).

All take 66x200 YUV crops as float32 channels-first tensors with raw pixel values [0, 255] and scale them to
[-1, 1] themselves (x / 127.5 - 1, as the original DAVE-2 did), so callers never normalise. All predict one
steering value per frame (Udacity convention: positive = right).

- DAVE-2: exactly the architecture of the original implementation (about 250k parameters).
- Epoch: conv 32-64-128 (3x3, ReLU, max-pool 2, dropout 0.25); the original flattens 128x8x25 = 25,600 values
  into Dense 1024 (26M parameters, ~105 MB). Here an average pool (4x5 windows) first reduces the 8x25 map to
  2x5, so Dense 1024 sees 1,280 values: 1.4M parameters, ~5.6 MB, and the 1024-unit layer is kept.
- Chauffeur: conv 16 (5x5), 20 (5x5), 40 (3x3), 60 (3x3), 80 (2x2), 128 (2x2), each with ReLU, spatial dropout
  and max-pool 2 (same padding), giving 384 features per frame; an LSTM (64 units) runs over the features of the
  last `sequence_length` frames (default 10, not the paper's 100, to stay cheap on a CPU) and a dense layer
  gives the steering of the last frame.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from selforacle.errors import UnknownIdError


def _scale(x: torch.Tensor) -> torch.Tensor:
    return x / 127.5 - 1.0


class DAVE2(nn.Module):
    """NVIDIA's DAVE-2: five convolutions (ELU), dropout 0.5, dense 100-50-10-1."""

    sequence_length = 1

    def __init__(self, dropout: float = 0.5) -> None:
        super().__init__()
        self.dropout = dropout
        self.features = nn.Sequential(
            nn.Conv2d(3, 24, 5, stride=2), nn.ELU(),
            nn.Conv2d(24, 36, 5, stride=2), nn.ELU(),
            nn.Conv2d(36, 48, 5, stride=2), nn.ELU(),
            nn.Conv2d(48, 64, 3), nn.ELU(),
            nn.Conv2d(64, 64, 3), nn.ELU(),
            nn.Dropout(dropout), nn.Flatten(),
        )
        self.head = nn.Sequential(
            nn.Linear(64 * 1 * 18, 100), nn.ELU(), nn.Linear(100, 50), nn.ELU(), nn.Linear(50, 10), nn.ELU(),
            nn.Linear(10, 1),
        )

    def get_params(self) -> dict[str, Any]:
        return {"dropout": self.dropout}

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N, 3, 66, 200) raw YUV -> (N,) steering."""
        return self.head(self.features(_scale(x))).squeeze(-1)


class Epoch(nn.Module):
    """Epoch (Udacity challenge 2): three conv blocks, average pool (the documented reduction), dense 1024, 1."""

    sequence_length = 1

    def __init__(self, dense_units: int = 1024, pool: tuple[int, int] = (4, 5), dropout: float = 0.5) -> None:
        super().__init__()
        self.dense_units, self.pool, self.dropout = dense_units, tuple(pool), dropout

        def block(cin: int, cout: int) -> list[nn.Module]:
            return [nn.Conv2d(cin, cout, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2), nn.Dropout(0.25)]

        self.features = nn.Sequential(*block(3, 32), *block(32, 64), *block(64, 128),
                                      nn.AvgPool2d(self.pool), nn.Flatten())
        flat = 128 * (8 // self.pool[0]) * (25 // self.pool[1])
        self.head = nn.Sequential(nn.Linear(flat, dense_units), nn.ReLU(), nn.Dropout(dropout),
                                  nn.Linear(dense_units, 1))

    def get_params(self) -> dict[str, Any]:
        return {"dense_units": self.dense_units, "pool": list(self.pool), "dropout": self.dropout}

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N, 3, 66, 200) raw YUV -> (N,) steering."""
        return self.head(self.features(_scale(x))).squeeze(-1)


class Chauffeur(nn.Module):
    """Chauffeur: a CNN feature extractor per frame, an LSTM over the last `sequence_length` frames, dense 1."""

    FEATURES = 128 * 1 * 3

    def __init__(self, sequence_length: int = 10, hidden: int = 64, spatial_dropout: float = 0.1) -> None:
        super().__init__()
        if sequence_length < 1:
            raise ValueError(f"sequence_length must be >= 1, got {sequence_length}")
        self.sequence_length, self.hidden, self.spatial_dropout = int(sequence_length), int(hidden), spatial_dropout
        layers: list[nn.Module] = []
        cin = 3
        for cout, k in ((16, 5), (20, 5), (40, 3), (60, 3), (80, 2), (128, 2)):
            pad: list[nn.Module] = [nn.ZeroPad2d((0, 1, 0, 1))] if k % 2 == 0 else []  # 'same' for even k
            layers += [*pad, nn.Conv2d(cin, cout, k, padding=k // 2 if k % 2 else 0), nn.ReLU(),
                       nn.Dropout2d(spatial_dropout), nn.MaxPool2d(2)]
            cin = cout
        self.cnn = nn.Sequential(*layers, nn.Flatten())
        self.rnn = nn.LSTM(self.FEATURES, hidden, batch_first=True)
        self.out = nn.Linear(hidden, 1)

    def get_params(self) -> dict[str, Any]:
        return {"sequence_length": self.sequence_length, "hidden": self.hidden,
                "spatial_dropout": self.spatial_dropout}

    def frame_features(self, x: torch.Tensor) -> torch.Tensor:
        """(N, 3, 66, 200) raw YUV -> (N, 384) per-frame features."""
        return self.cnn(_scale(x))

    def head(self, features: torch.Tensor) -> torch.Tensor:
        """(B, T, 384) features of consecutive frames -> (B, T) steering after each frame."""
        out, _ = self.rnn(features)
        return self.out(out).squeeze(-1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, T, 3, 66, 200) consecutive frames -> (B, T) steering at each step; (N, 3, 66, 200) -> (N,)."""
        if x.ndim == 4:
            return self.head(self.frame_features(x).unsqueeze(1))[:, -1]
        b, t = x.shape[:2]
        feats = self.frame_features(x.reshape(b * t, *x.shape[2:])).reshape(b, t, -1)
        return self.head(feats)


#: Model name -> class.
MODELS: dict[str, type[nn.Module]] = {"dave2": DAVE2, "epoch": Epoch, "chauffeur": Chauffeur}


def check_model_name(name: str) -> str:
    """Return `name` if it is a known model, else raise UnknownIdError listing them."""
    if name not in MODELS:
        raise UnknownIdError("driving model", name, tuple(MODELS))
    return name


def build_model(name: str, **params: Any) -> nn.Module:
    """Instantiate a driving model by name with its hyperparameters."""
    return MODELS[check_model_name(name)](**params)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
