"""Registry of monitor kinds, in the manner of gymnasium's: a spec per id, lazy imports, helpful errors."""

from __future__ import annotations

import importlib
import importlib.metadata
import warnings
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
    #: Whether `selforacle study` trains and evaluates this kind by default.
    in_study: bool = False
    #: A white-box kind: it watches a driving model, so the study fits one per driving model.
    white_box: bool = False

    def load(self) -> type:
        module, _, name = self.entry_point.partition(":")
        return getattr(importlib.import_module(module), name)


REGISTRY: dict[str, MonitorSpec] = {}
#: Entry-point group through which other packages add monitor kinds: ``name = "module:Class"``.
ENTRY_POINT_GROUP = "selforacle.monitors"
_plugins_loaded = False


def load_plugins() -> None:
    """Register the kinds that installed packages declare in the `selforacle.monitors` entry-point group, once.

    Nothing is imported until a kind is used; a plugin never replaces a kind registered by SelfOracle itself.
    """
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in REGISTRY:
            if REGISTRY[ep.name].entry_point != ep.value:
                warnings.warn(f"monitor plugin {ep.name!r} ({ep.value}) ignored: the kind is already registered",
                              stacklevel=2)
            continue
        dist = getattr(ep, "dist", None)
        register(ep.name, ep.value, description=f"plugin from {dist.name if dist else ep.value}")


def register(id: str, entry_point: str, *, description: str = "", in_study: bool = False, white_box: bool = False,
             **kwargs: Any) -> None:
    """Register a monitor kind; registering the same id twice with another entry point is an error."""
    spec = MonitorSpec(id, entry_point, kwargs, description, in_study, white_box)
    existing = REGISTRY.get(id)
    if existing is not None and existing != spec:
        raise SelfOracleError(f"monitor kind {id!r} is already registered as {existing.entry_point}")
    REGISTRY[id] = spec


def kinds() -> tuple[str, ...]:
    """Every registered monitor id (the CLI's and the study's choices)."""
    load_plugins()
    return tuple(REGISTRY)


def study_kinds() -> tuple[str, ...]:
    """The ids `selforacle study` runs by default."""
    return tuple(k for k, s in REGISTRY.items() if s.in_study)


def white_box_kinds() -> tuple[str, ...]:
    """The ids of the white-box kinds (the study fits one monitor per driving model for each)."""
    load_plugins()
    return tuple(k for k, s in REGISTRY.items() if s.white_box)


def display_name_of(monitor: Any) -> str:
    """Table/report name of any monitor: its own `display_name` (DeepRoad's labelled stand-in), else the kind in
    capitals (SAE ...)."""
    return getattr(monitor, "display_name", None) or str(monitor.kind).upper()


def spec(id: str) -> MonitorSpec:
    if id not in REGISTRY:
        load_plugins()
    try:
        return REGISTRY[id]
    except KeyError:
        raise UnknownIdError("monitor kind", id, kinds()) from None


def make(id: str, **overrides: Any):
    """Build an unfitted monitor of kind `id`; `overrides` go to its constructor."""
    s = spec(id)
    return s.load()(**{**s.kwargs, **overrides})


register("sae", "selforacle.monitors.sae:SAE", in_study=True, description="simple autoencoder, one dense hidden layer")
register("dae", "selforacle.monitors.dae:DAE", in_study=True, description="deep dense autoencoder, five hidden layers")
register("cae", "selforacle.monitors.cae:CAE", in_study=True, description="convolutional autoencoder")
register("vae", "selforacle.monitors.vae:VAE", in_study=True, description="variational autoencoder with KL term")
register("lstm", "selforacle.monitors.lstm:LSTM", in_study=True, description="sequence-based: previous k frames predict the current")
register("deeproad", "selforacle.monitors.deeproad:DeepRoad", in_study=True, description="DeepRoad baseline: VGG19 content+style features, PCA to 3-D, mean k-NN distance")
register("vae-mahalanobis", "selforacle.monitors.vae:VAE", scoring="mse+mahalanobis",
         description="VAE scored by its pixel error plus the Mahalanobis distance of its latent mean")
register("sae-gradient", "selforacle.monitors.sae:SAE", scoring="gradient", tails="both", in_study=True,
         description="SAE scored by the error of image gradients, both tails (sees a loss of contrast)")
register("sae-anisotropy", "selforacle.monitors.sae:SAE", scoring="hgradient+anisotropy", tails="both",
         calibration_blocks=5, in_study=True,
         description="SAE scored by its horizontal gradient error and the horizontal/vertical ratio, both tails "
                     "(also sees rain's vertical smear and streaks); calibration split spread over 5 "
                     "segments of each recording")
register("sae-camera", "selforacle.monitors.sae:SAE", scoring="hgradient+anisotropy+blockiness+intensity",
         tails="both", threshold_method="conformal",
         description="SAE scored by its horizontal gradient error, the horizontal/vertical ratio, the JPEG block "
                     "grid and the mean intensity, both tails, conformal threshold: the recommended monitor for "
                     "real camera frames")
register("mcdropout", "selforacle.monitors.mcdropout:MCDropout", in_study=True, white_box=True,
         description="white-box: variance of the driving model's steering over N passes with dropout on")
register("ensemble", "selforacle.monitors.ensemble:Ensemble", in_study=True, white_box=True,
         description="white-box: variance of the steering of M driving models trained with different seeds")
register("attention", "selforacle.monitors.attention:Attention", in_study=True, white_box=True,
         description="white-box: ThirdEye's SmoothGrad attention map of the steering (score mean or derivative)")
register("attention-derivative", "selforacle.monitors.attention:Attention", map_score="derivative", in_study=True,
         white_box=True,
         description="white-box: ThirdEye's attention map, scored by its change from the previous frame")
register("forecaster", "selforacle.monitors.forecaster:Forecaster",
         description="supervised: probability that a misbehaviour starts within the labelling's horizon, learnt "
                     "per driving model from labelled runs (frame statistics, telemetry, optional monitor values)")
