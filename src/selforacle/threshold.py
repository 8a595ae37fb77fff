"""Gamma fit of nominal reconstruction errors and the alarm thresholds theta = F^-1(1 - epsilon).

The paper fits the gamma by maximum likelihood with location 0: the rate equation gives scale = mean / shape,
and Newton's method solves log(shape) - digamma(shape) = log(mean(e)) - mean(log(e)) for the shape. (The paper
writes the pdf with a rate beta but then solves beta = mean/alpha, which is a scale: SelfOracle stores scipy's shape and
scale, scale = 1 / rate.)
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass

import numpy as np
from scipy import special, stats

from selforacle.errors import DataError

#: Epsilons whose thresholds a monitor stores by default.
DEFAULT_EPSILONS: tuple[float, ...] = (0.1, 0.05, 0.01, 0.005, 0.001, 0.0001)


def check_epsilon(epsilon: float) -> float:
    """Validate a false-alarm rate: a number strictly between 0 and 1."""
    if not isinstance(epsilon, int | float) or not 0.0 < float(epsilon) < 1.0 or math.isnan(epsilon):
        raise DataError(f"epsilon must be in (0, 1), got {epsilon!r}")
    return float(epsilon)


def check_errors(errors: Iterable[float], *, what: str = "errors") -> np.ndarray:
    """Return errors as a 1-D float64 array, refusing NaN, infinite, negative or too few values."""
    e = np.asarray(list(errors) if not isinstance(errors, np.ndarray) else errors, dtype=np.float64).ravel()
    if e.size < 2:
        raise DataError(f"need at least 2 {what} to fit a gamma distribution, got {e.size}")
    bad = ~np.isfinite(e)
    if bad.any():
        raise DataError(f"{what} contain {int(bad.sum())} NaN or infinite values (first at index {int(np.argmax(bad))})")
    if (e <= 0).any():
        raise DataError(f"{what} must be positive for a gamma fit; found {int((e <= 0).sum())} values <= 0")
    if np.ptp(e) == 0:
        raise DataError(f"all {e.size} {what} are equal ({e[0]:g}); a gamma distribution cannot be fitted")
    return e


def gamma_mle_shape(errors: np.ndarray, *, tol: float = 1e-12, max_iter: int = 100) -> float:
    """Newton's method on the shape of the gamma likelihood (location 0)."""
    s = math.log(errors.mean()) - float(np.log(errors).mean())
    if s <= 0:  # only when all values are equal (Jensen); check_errors refuses that
        raise DataError("errors have no spread; cannot fit a gamma distribution")
    # Minka's closed-form start is within a few percent of the root.
    alpha = (3.0 - s + math.sqrt((s - 3.0) ** 2 + 24.0 * s)) / (12.0 * s)
    for _ in range(max_iter):
        f = math.log(alpha) - special.digamma(alpha) - s
        df = 1.0 / alpha - special.polygamma(1, alpha)
        step = f / df
        new = alpha - step
        if new <= 0:
            new = alpha / 2.0
        if abs(new - alpha) <= tol * alpha:
            alpha = new
            break
        alpha = new
    return float(alpha)


@dataclass(frozen=True)
class GammaFit:
    """A fitted gamma distribution in scipy's parameterisation (location 0) and its goodness of fit."""

    shape: float
    scale: float
    n: int
    ks_statistic: float
    ks_pvalue: float

    def threshold(self, epsilon: float) -> float:
        """theta = F^-1(1 - epsilon): in nominal conditions a fraction epsilon of errors exceed it."""
        return float(stats.gamma.ppf(1.0 - check_epsilon(epsilon), self.shape, loc=0.0, scale=self.scale))

    def thresholds(self, epsilons: Iterable[float] = DEFAULT_EPSILONS) -> dict[float, float]:
        return {float(e): self.threshold(e) for e in epsilons}

    @property
    def rate(self) -> float:
        return 1.0 / self.scale

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> GammaFit:
        return cls(**{k: (int(v) if k == "n" else float(v)) for k, v in data.items()})

    def describe(self) -> str:
        verdict = "good" if self.ks_statistic < 0.05 else "fair" if self.ks_statistic < 0.1 else "poor"
        return (f"gamma shape={self.shape:.4g} scale={self.scale:.4g} (rate={self.rate:.4g}) on {self.n} errors; "
                f"KS statistic {self.ks_statistic:.3f} (p={self.ks_pvalue:.3g}, {verdict} fit)")


def fit_gamma(errors: Iterable[float]) -> GammaFit:
    """Fit a gamma distribution (location 0) to nominal errors by maximum likelihood."""
    e = check_errors(errors)
    with np.errstate(over="ignore", invalid="ignore"):
        shape = gamma_mle_shape(e)
        scale = float(e.mean() / shape)
    if not (math.isfinite(shape) and math.isfinite(scale) and shape > 0 and scale > 0):
        raise DataError(f"cannot fit a gamma to these {e.size} errors (largest {e.max():.3g}): the fit is "
                        f"shape={shape}, scale={scale}")
    ks = stats.kstest(e, "gamma", args=(shape, 0.0, scale))
    return GammaFit(shape=shape, scale=scale, n=int(e.size), ks_statistic=float(ks.statistic),
                    ks_pvalue=float(ks.pvalue))


#: How a monitor turns its calibration scores into thresholds.
THRESHOLD_METHODS: tuple[str, ...] = ("gamma", "conformal", "conformal-per-run")
#: The methods whose thresholds are conformal quantiles (pooled, or the highest of each calibration run's).
CONFORMAL_METHODS: tuple[str, ...] = ("conformal", "conformal-per-run")


def conformal_rank(n: int, epsilon: float) -> int:
    """The finite-sample (split-conformal) rank: ceil((n + 1)(1 - epsilon)), 1-based, of n calibration scores."""
    return int(math.ceil((n + 1) * (1.0 - check_epsilon(epsilon)) - 1e-9))


@dataclass(frozen=True)
class ConformalFit:
    """Distribution-free thresholds: theta(epsilon) is the ceil((n+1)(1-epsilon))-th smallest calibration score.

    For exchangeable nominal scores P(score > theta) <= epsilon whatever their distribution. Below
    epsilon = 1/(n+1) that rank exceeds n: no calibration score guarantees the rate, and theta is capped at the
    largest score (`capped` says so). Scores may be negative (trends).
    """

    scores: tuple[float, ...]

    @classmethod
    def fit(cls, scores: Iterable[float]) -> ConformalFit:
        s = np.asarray(list(scores) if not isinstance(scores, np.ndarray) else scores, dtype=np.float64).ravel()
        s = s[np.isfinite(s)]
        if s.size < 2:
            raise DataError(f"need at least 2 finite calibration scores for a conformal threshold, got {s.size}")
        return cls(tuple(float(v) for v in np.sort(s)))

    @property
    def n(self) -> int:
        return len(self.scores)

    def capped(self, epsilon: float) -> bool:
        return conformal_rank(self.n, epsilon) > self.n

    def threshold(self, epsilon: float) -> float:
        rank = min(conformal_rank(self.n, epsilon), self.n)
        return self.scores[max(rank, 1) - 1]

    def thresholds(self, epsilons: Iterable[float] = DEFAULT_EPSILONS) -> dict[float, float]:
        return {float(e): self.threshold(e) for e in epsilons}

    def describe(self) -> str:
        return (f"conformal: empirical quantile with the (n+1) correction on {self.n} calibration scores; "
                f"epsilon below {1 / (self.n + 1):.2g} is capped at the largest score")


@dataclass(frozen=True)
class PerRunConformalFit:
    """theta(epsilon) is the highest of the calibration runs' own conformal thresholds, so that no nominal
    calibration run alarms on more than epsilon of its frames.

    Pooling assumes the calibration runs exchangeable with the runs to come. Runs of different roads are not:
    a new road's nominal scores are like one run's, not like the mixture. Taking the worst run bounds the rate on
    every calibration run, at the price of a higher theta. A run too short for epsilon caps at its largest score.
    """

    runs: tuple[ConformalFit, ...]

    @classmethod
    def fit(cls, scores: Iterable[float], groups: Iterable[int]) -> PerRunConformalFit:
        s = np.asarray(list(scores) if not isinstance(scores, np.ndarray) else scores, dtype=np.float64).ravel()
        g = np.asarray(list(groups) if not isinstance(groups, np.ndarray) else groups).ravel()
        if len(g) != len(s):
            raise DataError(f"{len(s)} calibration scores but {len(g)} run labels")
        ok = np.isfinite(s)
        runs = [s[ok & (g == run)] for run in np.unique(g[ok])]
        runs = [r for r in runs if r.size >= 2]
        if not runs:
            raise DataError("need a calibration run with at least 2 finite scores for a per-run conformal threshold")
        return cls(tuple(ConformalFit.fit(r) for r in runs))

    @property
    def n(self) -> int:
        return sum(r.n for r in self.runs)

    def capped(self, epsilon: float) -> bool:
        return any(r.capped(epsilon) for r in self.runs)

    def threshold(self, epsilon: float) -> float:
        return max(r.threshold(epsilon) for r in self.runs)

    def thresholds(self, epsilons: Iterable[float] = DEFAULT_EPSILONS) -> dict[float, float]:
        return {float(e): self.threshold(e) for e in epsilons}

    def describe(self) -> str:
        sizes = [r.n for r in self.runs]
        return (f"conformal per run: the highest of {len(sizes)} calibration runs' own conformal thresholds "
                f"({min(sizes)}-{max(sizes)} scores each), so no calibration run alarms on more than epsilon of its "
                f"frames; epsilon below {1 / (min(sizes) + 1):.2g} is capped at a run's largest score")


def conformal_fit(method: str, scores: np.ndarray, groups: np.ndarray) -> ConformalFit | PerRunConformalFit:
    """The conformal fit a threshold method asks for: per calibration run for 'conformal-per-run', pooled
    otherwise (`groups` labels each score's run)."""
    if method == "conformal-per-run":
        return PerRunConformalFit.fit(scores, groups)
    return ConformalFit.fit(scores)
