"""The study's trend variants `<kind>-trend`: the trend of a kind's stored raw scores, recalibrated on its stored
calibration errors, so a trend costs no frame decoded."""

from __future__ import annotations

from typing import Any

import numpy as np

from selforacle.study.whitebox import ByDrivingModel


def trend_variant(kind: str, base: Any, horizon: int) -> Any:
    """The monitor of `<base>-trend`: the base's trend, recalibrated on its stored calibration errors."""
    if isinstance(base, ByDrivingModel):
        return ByDrivingModel(kind, {m: mon.with_filter("trend", trend_horizon=horizon)
                                     for m, mon in base.members.items()})
    from selforacle.monitors.registry import display_name_of

    variant = base.with_filter("trend", trend_horizon=horizon)
    variant.display_name = f"{display_name_of(base)}-TREND"
    return variant


def derived_losses(variant: Any, base: Any, model: str, base_losses: np.ndarray,
                   streams: np.ndarray | None = None) -> np.ndarray:
    """A trend variant's per-frame values of one run from its base kind's stored values of that run, each stream
    (`selforacle.restarts.restart_segments`) on its own."""
    if isinstance(variant, ByDrivingModel):
        raw = base.raw(model, base_losses)
        return variant.normalise(model, variant.member(model).apply_filter(raw, streams))
    return variant.apply_filter(base_losses, streams)
