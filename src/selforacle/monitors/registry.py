"""Registry of monitor kinds, in the manner of gymnasium's: a spec per id, lazy imports, helpful errors."""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any

from selforacle.errors import SelfOracleError, UnknownIdError


@dataclass(frozen=True)
class MonitorSpec:
    """A monitor kind: its id, the "module:Class" that implements it and default constructor overrides."""

    id: str
    entry_point: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    description: str = ""

    def load(self) -> type:
        module, _, name = self.entry_point.partition(":")
        return getattr(importlib.import_module(module), name)


REGISTRY: dict[str, MonitorSpec] = {}


def register(id: str, entry_point: str, *, description: str = "", **kwargs: Any) -> None:
    """Register a monitor kind; registering the same id twice with another entry point is an error."""
    spec = MonitorSpec(id, entry_point, kwargs, description)
    existing = REGISTRY.get(id)
    if existing is not None and existing != spec:
        raise SelfOracleError(f"monitor kind {id!r} is already registered as {existing.entry_point}")
    REGISTRY[id] = spec


def kinds() -> tuple[str, ...]:
    return tuple(REGISTRY)


def spec(id: str) -> MonitorSpec:
    try:
        return REGISTRY[id]
    except KeyError:
        raise UnknownIdError("monitor kind", id, kinds()) from None


def make(id: str, **overrides: Any):
    """Build an unfitted monitor of kind `id`; `overrides` go to its constructor."""
    s = spec(id)
    return s.load()(**{**s.kwargs, **overrides})


register("sae", "selforacle.monitors.sae:SAE", description="simple autoencoder, one dense hidden layer")
register("dae", "selforacle.monitors.dae:DAE", description="deep dense autoencoder, five hidden layers")
register("cae", "selforacle.monitors.cae:CAE", description="convolutional autoencoder")
register("vae", "selforacle.monitors.vae:VAE", description="variational autoencoder with KL term")
register("lstm", "selforacle.monitors.lstm:LSTM", description="sequence-based: previous k frames predict the current")
register("deeproad", "selforacle.monitors.deeproad:DeepRoad", description="DeepRoad baseline: VGG19 content+style features, PCA to 3-D, mean k-NN distance")
register("mcdropout", "selforacle.monitors.mcdropout:MCDropout",
         description="white-box: variance of the driving model's steering over N passes with dropout on")
register("ensemble", "selforacle.monitors.ensemble:Ensemble",
         description="white-box: variance of the steering of M driving models trained with different seeds")
register("attention", "selforacle.monitors.attention:Attention",
         description="white-box: ThirdEye's SmoothGrad attention map of the steering (score mean or derivative)")
