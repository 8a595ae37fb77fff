"""MC-Dropout: the variance of the driving model's steering over N stochastic passes with dropout on.

Grewal, Tonella, Stocco (ICST 2024). All three driving models have dropout layers: DAVE-2 one (0.5, after the
last convolution), Epoch four (0.25 after each conv block, 0.5 in the dense head), Chauffeur six (spatial
dropout 0.1 in each conv block), so no dropout is added. `scope="all"` (default) samples every dropout layer:
N passes per frame, batched as one forward pass of N copies; the layers before the first dropout are
deterministic and run once. `scope="last"` samples only the last dropout
layer: the layers before it run once and only the rest runs N times (for DAVE-2, whose only dropout is its
last, both scopes are the same; for Epoch and Chauffeur "last" is far cheaper). Chauffeur's LSTM head runs over
each pass's features of the frame's window. The score is the sample variance (ddof 1) of the N steerings. A
frame's masks are seeded by the monitor's seed and its pixels (`whitebox.frame_seed`), so it scores the same in
any batch and online; each scored frame draws masks for its own window.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from selforacle.errors import DataError
from selforacle.monitors.whitebox import (
    DROPOUT_TYPES,
    WhiteBoxMonitor,
    chunked,
    dropout_on,
    frame_layers,
    frame_seed,
    run_layers,
    scale,
    to_tensor,
)

SCOPES = ("all", "last")
#: Frame copies per forward pass (bounds memory: N passes x frames).
COPIES_PER_PASS = 256


class MCDropout(WhiteBoxMonitor):
    """Variance of the steering over `passes` stochastic forward passes (dropout on at inference)."""

    kind = "mcdropout"

    def __init__(self, *, passes: int = 32, scope: str = "all", **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.passes = passes
        self.scope = scope

    def _check_params(self) -> None:
        super()._check_params()
        if int(self.passes) < 2:
            raise DataError(f"passes must be >= 2 (a variance needs two), got {self.passes}")
        if self.scope not in SCOPES:
            raise DataError(f"scope must be one of {', '.join(SCOPES)}, got {self.scope!r}")

    def split(self) -> tuple[list, list]:
        """(deterministic prefix, stochastic suffix) of the per-frame layers under this scope."""
        layers = frame_layers(self.driver.model)
        at = [i for i, m in enumerate(layers) if isinstance(m, DROPOUT_TYPES)]
        cut = at[0] if self.scope == "all" else at[-1]  # the layers before the first dropout are deterministic
        return layers[:cut], layers[cut:]

    @torch.inference_mode()
    def _score_items(self, frames: np.ndarray, idx: np.ndarray) -> np.ndarray:
        model = self.driver.model
        needed, window = self.windows(idx)
        prefix, suffix = self.split()
        h = run_layers(prefix, scale(to_tensor(frames[needed])))  # deterministic: once for all the frames needed
        n = int(self.passes)
        length = window.shape[1]
        per_pass = max(1, COPIES_PER_PASS // length)
        out = np.empty(len(idx))
        # each frame's masks are seeded by its own pixels (`frame_seed`): it scores the same in any batch and online
        generator_state = torch.random.get_rng_state()
        try:
            for j, item in enumerate(idx):
                own = h[torch.from_numpy(window[j])]  # the item's window: (L, ...) per-frame activations
                torch.manual_seed(frame_seed(self.seed, frames[item]))
                outputs = []
                with dropout_on(suffix):
                    for part in chunked(n, per_pass):
                        m = part.stop - part.start
                        o = run_layers(suffix, own.repeat(m, *([1] * (own.ndim - 1))))
                        o = o.reshape(m, length, *o.shape[1:])
                        outputs.append(o.squeeze(-1) if o.shape[-1] == 1 else o)
                per_frame = torch.cat(outputs)  # (N, L) steering or (N, L, 384) Chauffeur features
                steer = self.steering_from(model, per_frame, np.arange(length)[None, :])  # (N, 1)
                out[j] = float(steer.double().var(dim=0, unbiased=True)[0])
        finally:
            torch.random.set_rng_state(generator_state)
        return out
