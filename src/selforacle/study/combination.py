"""`combo`: the standardised sum of a white-box trend and an autoencoder trend, a fixed rule with nothing learned."""

from __future__ import annotations

from typing import Any

import numpy as np

from selforacle.study.kinds import COMBO, COMBO_PARTS, REFERENCE_EPSILON
from selforacle.study.whitebox import ByDrivingModel, MadeOfParts
from selforacle.threshold import DEFAULT_EPSILONS, ConformalFit, fit_gamma


def _tail_aligned(a: np.ndarray, ga: np.ndarray, b: np.ndarray, gb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Values of two calibration series paired by run and by position from each run's end (both are the last
    20% of the same nominal recordings, up to rounding)."""
    xs, ys = [], []
    for g in np.intersect1d(np.unique(ga), np.unique(gb)):
        x, y = a[ga == g], b[gb == g]
        n = min(len(x), len(y))
        xs.append(x[len(x) - n:])
        ys.append(y[len(y) - n:])
    return np.concatenate(xs), np.concatenate(ys)


class Combination:
    """`combo`: z(white-box trend) + z(autoencoder trend), a fixed rule with nothing learned.

    Each part is standardised as `ByDrivingModel` does (0 = median nominal value, 1 = its 5% threshold; the
    white-box part per driving model); the sum is calibrated on the *same* nominal frames (both parts' stored
    calibration values, paired by run and position) and thresholded conformally, pooled over the models.
    """

    kind = COMBO
    display_name = "COMBO"

    def __init__(self, whitebox: ByDrivingModel, autoencoder: Any) -> None:
        self.whitebox, self.autoencoder = whitebox, autoencoder
        cal = autoencoder._calibration_scores()
        a = float(np.median(cal))
        b = float(autoencoder.threshold(REFERENCE_EPSILON)) - a
        self.ae_scale_ = (a, b if b > 0 else (float(cal.std()) or 1.0))
        ae_values = autoencoder.apply_filter(autoencoder.calibration_errors_, autoencoder.calibration_groups_)
        sums = []
        for model, member in whitebox.members.items():
            wb = member.apply_filter(member.calibration_errors_, member.calibration_groups_)
            wb, ae = _tail_aligned(wb, member.calibration_groups_, ae_values,
                                   autoencoder.calibration_groups_)
            sums.append(whitebox.normalise(model, wb) + self.ae_z(ae))
        total = np.concatenate(sums)
        self.conformal_ = ConformalFit.fit(total)  # refuses fewer than 2 finite paired values
        finite = total[np.isfinite(total)]
        self.gamma_shift_ = -float(finite.min()) + max(0.01 * float(finite.std()), 1e-12)
        self.gamma_ = fit_gamma(finite + self.gamma_shift_)  # shown only; thresholds are conformal
        self.filter_k_ = 1
        self.thresholds_ = self.conformal_.thresholds(DEFAULT_EPSILONS)

    def ae_z(self, values: np.ndarray) -> np.ndarray:
        a, b = self.ae_scale_
        return (np.asarray(values, dtype=np.float64) - a) / b

    def threshold(self, epsilon: float) -> float:
        return self.conformal_.threshold(epsilon)

    def get_params(self) -> dict[str, Any]:
        return {"parts": list(COMBO_PARTS), "rule": "z(white-box trend) + z(autoencoder trend)",
                "autoencoder_scale": list(self.ae_scale_)}

    def for_model(self, model: str) -> _CombinationForModel:
        """The combination online for a run driven by `model` (its white-box part that model's monitor)."""
        return _CombinationForModel(self, model)

    def for_run(self, model: str, track: str | None = None, direction: str = "normal") -> _CombinationForModel:
        """What watches a run driven by `model` (on any track): `for_model(model)`."""
        return self.for_model(model)

    def losses(self, whitebox_z: np.ndarray, autoencoder_values: np.ndarray) -> np.ndarray:
        """A run's combo values from its stored white-box trend (already z) and autoencoder trend values."""
        return np.asarray(whitebox_z, dtype=np.float64) + self.ae_z(autoencoder_values)


class _CombinationForModel(MadeOfParts):
    """`combo` online: each frame's value is z(white-box trend) + z(autoencoder trend), the sum `losses` stores."""

    def __init__(self, owner: Combination, model: str) -> None:
        self.owner = owner
        self.whitebox = owner.whitebox.for_model(model)
        self.filter_k_ = owner.filter_k_
        self.display_name = owner.display_name

    def threshold(self, epsilon: float) -> float:
        return self.owner.threshold(epsilon)

    def online_parts(self) -> list[Any]:
        return [self.whitebox, self.owner.autoencoder]

    def stream(self) -> _SumStream:
        return _SumStream(self.whitebox.stream(), self.owner.autoencoder.stream(), self.owner.ae_z)


class _SumStream:
    def __init__(self, whitebox: Any, autoencoder: Any, ae_z: Any) -> None:
        self.whitebox, self.autoencoder, self.ae_z = whitebox, autoencoder, ae_z

    def push(self, frame: np.ndarray) -> float | None:
        wb, ae = self.whitebox.push(frame), self.autoencoder.push(frame)
        return None if wb is None or ae is None else float(wb) + float(self.ae_z(ae))
