"""A monitor's calibration: the held-out split, the filter k chosen from the data, the thresholds (gamma or
conformal) and the optional trend filter, kept apart from what a kind learns (`selforacle.monitors.base`).

`Calibrated` is the part of `Monitor` that turns raw calibration errors into thresholds; it reads the
parameters the monitor stores (`filter`, `filter_k`, `threshold_method`, `trend_horizon`, `trend_window`).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Self

import numpy as np

from selforacle.errors import DataError, ThresholdNotInferredError
from selforacle.filters import trend
from selforacle.threshold import (
    CONFORMAL_METHODS,
    DEFAULT_EPSILONS,
    GammaFit,
    check_epsilon,
    conformal_fit,
    fit_gamma,
)

#: Filter k when the calibration errors are too few to estimate their correlation length.
FALLBACK_FILTER_K = 4
MAX_FILTER_K = 12


def choose_filter_k(errors: np.ndarray, groups: np.ndarray | None = None) -> int:
    """Filter length from data: the lag at which the autocorrelation of nominal errors drops below 1/e.

    Averaging over about one correlation time removes single-frame outliers without smearing the changes
    the error really makes; clipped to [1, MAX_FILTER_K] (1 s at 12 fps).
    """
    e = np.asarray(errors, dtype=np.float64)
    mask = np.isfinite(e)
    if groups is None:
        groups = np.zeros(len(e), dtype=np.int64)
    series = [e[(groups == g) & mask] for g in np.unique(groups)]
    series = [s - s.mean() for s in series if len(s) > 2 * MAX_FILTER_K]
    if not series:
        return FALLBACK_FILTER_K
    var = sum(float((s * s).sum()) for s in series)
    if var <= 0:
        return 1
    for lag in range(1, MAX_FILTER_K + 1):
        acf = sum(float((s[:-lag] * s[lag:]).sum()) for s in series) / var
        if acf < 1 / math.e:
            return lag
    return MAX_FILTER_K


def calibration_mask(groups: np.ndarray, split: float, blocks: int = 1) -> np.ndarray:
    """True for the held-out calibration frames: the last `split` fraction of each of `blocks` equal segments of
    each run (one block: the run's last frames, contiguous, no leakage).

    More blocks spread the calibration frames over the run, so that they see every part of a lap and not only
    its end; each block stays contiguous, so only its first frames neighbour training frames.
    """
    mask = np.zeros(len(groups), dtype=bool)
    if split <= 0:
        return mask
    for g in np.unique(groups):
        idx = np.flatnonzero(groups == g)
        edges = np.round(np.linspace(0, len(idx), max(1, min(int(blocks), len(idx))) + 1)).astype(int)
        for start, stop in zip(edges[:-1], edges[1:], strict=True):
            n_cal = int(round((stop - start) * split))
            if n_cal:
                mask[idx[stop - n_cal:stop]] = True
    return mask


def stride_mask(groups: np.ndarray, stride: int) -> np.ndarray:
    """True for every `stride`-th frame of each run, from its first (the frames a strided monitor scores)."""
    groups = np.asarray(groups)
    mask = np.zeros(len(groups), dtype=bool)
    for g in np.unique(groups):
        mask[np.flatnonzero(groups == g)[:: int(stride)]] = True
    return mask


def trend_by_group(errors: np.ndarray, groups: np.ndarray, k: int, horizon: int, window: int) -> np.ndarray:
    """`selforacle.filters.trend` of each run's errors on its own (a trend never crosses runs)."""
    out = np.full(len(errors), np.nan)
    for g in np.unique(groups):
        idx = np.flatnonzero(groups == g)
        out[idx] = trend(np.asarray(errors, dtype=np.float64)[idx], k, horizon, window)
    return out


class Calibrated:
    """Thresholds, filter k and trend of a monitor, fitted on its raw calibration errors (`_calibrate`) and
    rebuilt from the stored ones (`with_filter`, a loaded file)."""

    filter: str
    filter_k: int | None
    threshold_method: str | None
    trend_horizon: int
    trend_window: int
    #: The gamma of the calibration scores: None until `fit` or a loaded file sets it (the monitor is not fitted).
    gamma_: GammaFit | None = None

    @property
    def threshold_method_(self) -> str:
        """The method in force: the chosen one, else conformal for trends (they can be negative) and gamma otherwise."""
        return self.threshold_method or ("conformal" if self.filter == "trend" else "gamma")

    def _choose_k(self, errors: np.ndarray, groups: np.ndarray) -> int:
        """Filter k from the calibration errors, in frames: a strided monitor's k (in scored frames) times its stride."""
        if self.filter_k:
            return int(self.filter_k)
        stride = int(getattr(self, "score_stride", 1) or 1)
        k = choose_filter_k(errors, groups)
        return k if stride == 1 else max(stride, min(k * stride, max(MAX_FILTER_K, stride)))

    def _calibrate(self, errors: np.ndarray, groups: np.ndarray, epsilons: tuple[float, ...] = DEFAULT_EPSILONS
                   ) -> np.ndarray:
        """Fit the thresholds on raw calibration errors (their trend with filter=trend); returns the finite scores.

        The gamma needs positive values: scores reaching 0 or below are shifted above 0 first (`gamma_shift_`).
        """
        self.calibration_errors_ = np.asarray(errors, dtype=np.float64)
        self.calibration_groups_ = np.asarray(groups, dtype=np.int64)
        self.smooth_k_ = self._choose_k(self.calibration_errors_, self.calibration_groups_)
        finite = self._calibration_scores()
        self.filter_k_ = 1 if self.filter == "trend" else self.smooth_k_
        low = float(finite.min())
        self.gamma_shift_ = 0.0 if low > 0 else -low + max(0.01 * float(finite.std()), 1e-12)
        self.gamma_ = fit_gamma(finite + self.gamma_shift_)
        self.thresholds_ = {float(e): self._theta(e) for e in epsilons}
        return finite

    def _calibration_scores(self) -> np.ndarray:
        """Finite calibration scores under this monitor's filter; also (re)builds the conformal fit."""
        return self.calibration_runs()[0]

    def calibration_runs(self) -> tuple[np.ndarray, np.ndarray]:
        """Finite calibration scores under this monitor's filter and the calibration run of each; also (re)builds
        the conformal fit (pooled, or per run with threshold_method 'conformal-per-run')."""
        e = self.apply_filter(self.calibration_errors_, self.calibration_groups_)
        ok = np.isfinite(e)
        finite, groups = e[ok], np.asarray(self.calibration_groups_)[ok]
        if finite.size < 2:
            raise DataError(f"only {finite.size} finite calibration scores (filter {self.filter!r}): give longer "
                            "calibration runs or a shorter --trend-horizon")
        self.conformal_ = conformal_fit(self.threshold_method_, finite, groups)
        return finite, groups

    def _theta(self, epsilon: float) -> float:
        if self.threshold_method_ in CONFORMAL_METHODS and getattr(self, "conformal_", None) is not None:
            return self.conformal_.threshold(epsilon)
        return self.gamma_.threshold(epsilon) - getattr(self, "gamma_shift_", 0.0)

    def with_filter(self, filter: str, *, trend_horizon: int | None = None, threshold_method: str | None = None
                    ) -> Self:
        """A copy (sharing the learned state) with another filter, recalibrated on the stored calibration errors."""
        self._check_fitted()
        if getattr(self, "calibration_errors_", None) is None:
            raise DataError("this monitor file predates stored calibration errors (format 1): retrain it")
        other = copy.copy(self)
        other.filter = filter
        other.threshold_method = threshold_method
        if trend_horizon is not None:
            other.trend_horizon = int(trend_horizon)
        other._check_params()
        other._calibrate(self.calibration_errors_, self.calibration_groups_, tuple(self.thresholds_))
        return other

    def apply_filter(self, errors: np.ndarray, groups: np.ndarray | None = None) -> np.ndarray:
        """Raw per-frame errors -> this monitor's scores: themselves, or their trend per run (filter=trend)."""
        errors = np.asarray(errors, dtype=np.float64)
        if self.filter != "trend":
            return errors
        groups = np.zeros(len(errors), dtype=np.int64) if groups is None else np.asarray(groups)
        return trend_by_group(errors, groups, self.smooth_k_, int(self.trend_horizon), int(self.trend_window))

    def threshold(self, epsilon: float) -> float:
        """theta at false-alarm rate epsilon (from the stored table, else computed by the threshold method)."""
        if self.gamma_ is None:
            raise ThresholdNotInferredError(f"{type(self).__name__} has no fitted gamma: call fit() or load()")
        epsilon = check_epsilon(epsilon)
        for eps, theta in self.thresholds_.items():
            if math.isclose(eps, epsilon, rel_tol=1e-12):
                return theta
        return self._theta(epsilon)


def permute_rows(array: np.ndarray, order: np.ndarray) -> None:
    """Reorder `array`'s rows in place so that row i holds what row order[i] held (`order` a permutation), one
    row of extra memory: cycle by cycle instead of `array[order]`, which copies the whole array."""
    done = np.zeros(len(order), dtype=bool)
    for start in range(len(order)):
        if done[start] or order[start] == start:
            continue
        held = array[start].copy()
        j = start
        while True:
            done[j] = True
            k = int(order[j])
            if k == start:
                array[j] = held
                break
            array[j] = array[k]
            j = k


@contextmanager
def split_in_place(frames: np.ndarray, calibration: np.ndarray) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(training rows, calibration rows) of `frames` as views, each part in its original order: the rows are
    partitioned in place while the block runs and put back after it, so a fit on a large set of frames holds no
    copy of them. A read-only array gives copies instead."""
    train_idx, cal_idx = np.flatnonzero(~calibration), np.flatnonzero(calibration)
    if not frames.flags.writeable:
        yield frames[train_idx], frames[cal_idx]
        return
    order = np.concatenate([train_idx, cal_idx])
    permute_rows(frames, order)
    try:
        yield frames[:len(train_idx)], frames[len(train_idx):]
    finally:
        permute_rows(frames, np.argsort(order))
