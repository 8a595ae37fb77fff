"""Score options of the reconstructors: which per-frame measure(s) of (x, x', latent code) become the score.

Fog and snow lower the contrast, so a frame with less detail is *easier* to reconstruct and the pixel error falls.
The options here see that too. A score is a `+`-joined list of measures:

- `mse`: mean squared pixel error d(x, x') (the paper's score; the default);
- `ssim`: 1 - SSIM(x, x') (structural error: local luminance, contrast and structure; pytorch-msssim);
- `gradient`: mean squared error of the image gradients (finite differences) of x and x';
- `vgradient`, `hgradient`: the same error of the vertical (along the height) and the horizontal gradient alone.
  Rain smears the frame vertically (less vertical detail) and draws near-vertical streaks (more horizontal
  detail), so the two move in opposite directions and their sum, `gradient`, hides it; apart and two-sided,
  each sees its own side;
- `anisotropy`: the horizontal over the vertical gradient error. Scene detail moves both errors together, so
  their ratio is steady on nominal frames while rain (and other direction-bound blur or streaks) shifts it;
- `blockiness`: how much stronger the horizontal steps of x are across JPEG's 8-pixel block boundaries than
  between them (a 320-pixel-wide camera frame at the default 160-pixel width: every 4th column). A frame that was
  compressed hard shows its block grid; the reconstruction is not needed;
- `intensity`: the mean intensity of x itself, a brightness shift either way (two-sided: brighter or darker);
- `mahalanobis`: squared Mahalanobis distance of the latent code to the training codes (Ledoit-Wolf covariance,
  scikit-learn), a latent-density score that also rises when the code moves *towards* low-detail frames.

and `tails` is `upper` (a high measure is anomalous) or `both` (a two-sided test: both tails of the measure's
distribution on the calibration split). A single measure with `tails="upper"` is the raw measure. Otherwise each
measure m becomes a tail surprise under a gamma fitted to its calibration values: -log(1 - F(m)) for the upper
tail, -log(2 min(F(m), 1 - F(m))) for both tails (each tail at epsilon/2), and the score is their sum. Under
nominal frames a surprise is about Exp(1), so the gamma threshold fitted on the calibration scores, and the
single rule score >= theta, stay as they are.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from scipy import stats

from selforacle.errors import DataError
from selforacle.threshold import GammaFit, fit_gamma

MEASURES: tuple[str, ...] = ("mse", "ssim", "gradient", "vgradient", "hgradient", "anisotropy", "blockiness",
                               "intensity", "mahalanobis")
#: Columns between JPEG block boundaries in a prepared frame (8 camera pixels, halved by the default resize).
BLOCK_PERIOD = 4
TAILS: tuple[str, ...] = ("upper", "both")
#: Latent codes used to estimate the covariance (a random subset of the training frames when there are more).
MAX_COVARIANCE_FRAMES = 5000
#: Added to every surprise so that scores stay positive (the gamma threshold needs positive values).
MIN_SURPRISE = 1e-9
#: Cap of a surprise (a tail probability of 1e-304), where the tail probability underflows to 0.
MAX_SURPRISE = 700.0


def parse_score(score: str, allowed: Sequence[str] = MEASURES) -> tuple[str, ...]:
    """'mse+ssim' -> ('mse', 'ssim'), refusing unknown, repeated or no measures (DataError names the valid ones)."""
    parts = tuple(p.strip() for p in str(score).split("+"))
    bad = [p for p in parts if p not in allowed]
    if bad or not parts:
        raise DataError(f"unknown score {score!r}: use one or more of {', '.join(allowed)} joined by '+'")
    if len(set(parts)) != len(parts):
        raise DataError(f"score {score!r} repeats a measure")
    return parts


def check_tails(tails: str) -> str:
    if tails not in TAILS:
        raise DataError(f"unknown tails {tails!r}: use one of {', '.join(TAILS)}")
    return tails


def per_frame_mse(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """d(x, x') = mean over channels and pixels of the squared difference, one value per frame."""
    return (x - y).pow(2).flatten(1).mean(dim=1)


def per_frame_ssim_error(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """1 - SSIM(x, x') per frame (11x11 Gaussian window, data range 1), >= 0 up to rounding."""
    from pytorch_msssim import ssim

    return (1.0 - ssim(x, y, data_range=1.0, size_average=False)).clamp_min(1e-8)


def image_gradients(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Forward differences along height and width of (N, C, H, W) images."""
    return x[..., 1:, :] - x[..., :-1, :], x[..., :, 1:] - x[..., :, :-1]


def per_frame_vertical_gradient_error(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Mean squared error of the vertical image gradients (differences along the height) of x and x', per frame."""
    return per_frame_mse(image_gradients(x)[0], image_gradients(y)[0])


def per_frame_horizontal_gradient_error(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Mean squared error of the horizontal image gradients (differences along the width) of x and x', per frame."""
    return per_frame_mse(image_gradients(x)[1], image_gradients(y)[1])


def per_frame_gradient_error(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Mean squared error of the vertical and horizontal image gradients of x and x', per frame."""
    return per_frame_vertical_gradient_error(x, y) + per_frame_horizontal_gradient_error(x, y)


def per_frame_gradient_anisotropy(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Horizontal over vertical gradient error of x and x', per frame (> 0: each error is floored)."""
    v = per_frame_vertical_gradient_error(x, y).clamp_min(1e-12)
    return per_frame_horizontal_gradient_error(x, y).clamp_min(1e-12) / v


def per_frame_blockiness(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Mean absolute horizontal step of x across block boundaries (between columns BLOCK_PERIOD k - 1 and
    BLOCK_PERIOD k) over the mean step elsewhere, per frame; y is not used."""
    steps = image_gradients(x)[1].abs().mean(dim=(1, 2))  # (N, W - 1)
    boundary = (torch.arange(steps.shape[1]) % BLOCK_PERIOD) == BLOCK_PERIOD - 1
    return steps[:, boundary].mean(dim=1) / steps[:, ~boundary].mean(dim=1).clamp_min(1e-6)


def per_frame_intensity(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Mean intensity of x per frame (channels and pixels, floored above 0 for the gamma fit); y is not used."""
    return x.flatten(1).mean(dim=1).clamp_min(1e-6)


PIXEL_MEASURES = {"mse": per_frame_mse, "ssim": per_frame_ssim_error, "gradient": per_frame_gradient_error,
                  "vgradient": per_frame_vertical_gradient_error, "hgradient": per_frame_horizontal_gradient_error,
                  "anisotropy": per_frame_gradient_anisotropy, "blockiness": per_frame_blockiness,
                  "intensity": per_frame_intensity}


class LatentDensity:
    """Squared Mahalanobis distance of latent codes to the training codes' mean (Ledoit-Wolf shrunk covariance)."""

    def __init__(self, mean: np.ndarray, precision: np.ndarray) -> None:
        self.mean = np.asarray(mean, dtype=np.float64)
        self.precision = np.asarray(precision, dtype=np.float64)

    @classmethod
    def fit(cls, codes: np.ndarray) -> LatentDensity:
        from sklearn.covariance import LedoitWolf

        codes = np.asarray(codes, dtype=np.float64)
        if len(codes) < 2:
            raise DataError(f"need at least 2 latent codes to estimate a covariance, got {len(codes)}")
        est = LedoitWolf().fit(codes)
        return cls(est.location_, est.precision_)

    def distance(self, codes: np.ndarray) -> np.ndarray:
        d = np.asarray(codes, dtype=np.float64) - self.mean
        return np.einsum("ij,jk,ik->i", d, self.precision, d).clip(min=1e-12)

    def to_state(self) -> dict[str, torch.Tensor]:
        return {"mean": torch.from_numpy(self.mean), "precision": torch.from_numpy(self.precision)}

    @classmethod
    def from_state(cls, state: dict[str, torch.Tensor]) -> LatentDensity:
        return cls(state["mean"].numpy(), state["precision"].numpy())


def tail_surprise(values: np.ndarray, fit: GammaFit, tails: str) -> np.ndarray:
    """-log of the tail probability of `values` under `fit`: upper tail, or twice the smaller tail (both)."""
    v = np.asarray(values, dtype=np.float64)
    log_tail = stats.gamma.logsf(v, fit.shape, scale=fit.scale)  # log space: no saturation far in the tails
    if tails == "both":
        log_tail = np.log(2.0) + np.minimum(log_tail, stats.gamma.logcdf(v, fit.shape, scale=fit.scale))
    return np.clip(-log_tail, 0.0, MAX_SURPRISE) + MIN_SURPRISE


class ScoreFunction:
    """Turns the measures of a batch into the score; holds what was fitted (latent density, reference gammas)."""

    def __init__(self, score: str = "mse", tails: str = "upper", allowed: Sequence[str] = MEASURES) -> None:
        self.measures = parse_score(score, allowed)
        self.tails = check_tails(tails)
        self.density: LatentDensity | None = None
        self.references: dict[str, GammaFit] = {}

    @property
    def needs_latent(self) -> bool:
        return "mahalanobis" in self.measures

    @property
    def is_raw(self) -> bool:
        """A single upper-tail measure is scored as it is (the plain reconstruction error for 'mse')."""
        return len(self.measures) == 1 and self.tails == "upper"

    def measure(self, x: torch.Tensor, y: torch.Tensor, latent: torch.Tensor | None) -> dict[str, np.ndarray]:
        """Each measure per frame, for targets x, reconstructions y and (when needed) latent codes."""
        out: dict[str, np.ndarray] = {}
        for name in self.measures:
            if name == "mahalanobis":
                if self.density is None or latent is None:
                    raise RuntimeError("the latent density is not fitted")
                out[name] = self.density.distance(latent.double().numpy())
            else:
                out[name] = PIXEL_MEASURES[name](x, y).double().numpy()
        return out

    def combine(self, measures: dict[str, np.ndarray]) -> np.ndarray:
        """The score: the raw measure, or the sum of the measures' tail surprises under their reference gammas."""
        if self.is_raw:
            return measures[self.measures[0]]
        return sum(tail_surprise(measures[n], self.references[n], self.tails) for n in self.measures)

    def fit_density(self, codes: np.ndarray, seed: int = 0) -> None:
        if len(codes) > MAX_COVARIANCE_FRAMES:
            codes = codes[np.random.default_rng(seed).choice(len(codes), MAX_COVARIANCE_FRAMES, replace=False)]
        self.density = LatentDensity.fit(codes)

    def fit_references(self, measures: dict[str, np.ndarray]) -> None:
        """Reference gammas of each measure on the calibration frames (not needed for a raw score)."""
        self.references = {}
        if self.is_raw:
            return
        for name in self.measures:
            values = measures[name]
            self.references[name] = fit_gamma(values[np.isfinite(values)])

    def to_state(self) -> dict[str, Any]:
        return {"density": None if self.density is None else self.density.to_state(),
                "references": {n: g.to_dict() for n, g in self.references.items()}}

    def load_state(self, state: dict[str, Any] | None) -> None:
        state = state or {}
        density = state.get("density")
        self.density = None if density is None else LatentDensity.from_state(density)
        self.references = {n: GammaFit.from_dict(g) for n, g in state.get("references", {}).items()}
