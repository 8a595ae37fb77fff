"""The study's kind families as objects: how the study fits, scores and reloads the kinds of each family.

- `Framed`: fitted once on the collected nominal frames (`training_params` feeds the training groups), scored
  frame by frame from the decoded recordings.
- `PerDrivingModel`: a white-box kind, one monitor per driving model (`study.whitebox`), scored frame by frame.
- `CrossFitted`: learnt from the labelled grid runs after scoring, cross-fitted by track (`study.forecasting`).
- `Trend` and `Combination` (both `Derived`): computed from other kinds' stored values, no frame decoded.

The orchestrator asks a kind's family (`family_of(kind)`, from the record `selforacle.study.kinds.study_kind`)
and never its name. Every family closes the loop the same way (`closes_the_loop`,
`selforacle.study.online.monitor_for_run`).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from selforacle.evaluation.step_keys import cost_key, score_key
from selforacle.restarts import restart_segments
from selforacle.study.context import StudyContext
from selforacle.study.kinds import (
    COMBO,
    COMBO_PARTS,
    FIT_DERIVED,
    FIT_LABELLED_RUNS,
    FIT_NOMINAL,
    FIT_PER_DRIVING_MODEL,
    study_kind,
    trend_base,
)


class Family:
    """What the study does with the kinds of one family; the base does nothing, so each family says only its own."""

    #: A family of a higher stage is fitted and scored after the lower ones (a derived kind after its parts).
    stage = 0
    #: Scored frame by frame from the decoded recordings (`frame_source`).
    scores_frames = False
    #: Every study kind runs online through `monitor_for_run`, with the thresholds of its open-loop evaluation.
    closes_the_loop = True

    def training_params(self, study: StudyContext, kind: str) -> dict[str, Any] | None:
        """Constructor parameters when the kind trains on the collected nominal frames; None: it does not."""
        return None

    def fitted(self, study: StudyContext, kind: str, monitors: dict[str, Any]) -> Any | None:
        """The kind's monitor before scoring, fitted or reused (`monitors`: those of lower stages); None: not yet."""
        return None

    def reloaded(self, study: StudyContext, kind: str, monitors: dict[str, Any]) -> Any | None:
        """The kind's monitor of a finished study, from its files (what a closed-loop worker watches with)."""
        return self.fitted(study, kind, monitors)

    def frame_source(self, study: StudyContext, kind: str, monitor: Any, model: str) -> tuple[Path, tuple | None]:
        """The monitor file that scores a run of driving model `model`, and the scale of its values (None: raw)."""
        raise TypeError(f"{kind} is not scored from frames")

    def score_stored(self, study: StudyContext, kind: str, monitors: dict[str, Any], ids: dict[str, int],
                     run_models: dict[str, str]) -> Any | None:
        """After the frames are scored: store the kind's values of every run; returns the kind's monitor when this
        step made it (learnt from the labelled runs), else None."""
        return None


class Framed(Family):
    """Fitted once on the collected nominal frames, scored frame by frame."""

    scores_frames = True

    def training_params(self, study: StudyContext, kind: str) -> dict[str, Any] | None:
        """The seed and epochs; a kind that takes VGG weights (DeepRoad) its weights or stand-in, None without."""
        from selforacle.monitors import spec

        cfg = study.cfg
        params: dict[str, Any] = {"seed": cfg.seed}
        cls = spec(kind).load()
        if "vgg_weights" in cls._param_names():
            from selforacle.monitors.deeproad import study_params

            extra = study_params(cfg.vgg_weights, cfg.deeproad_standin, quick=cfg.quick)
            if extra is None:
                study.log(f"notice: {cls.__name__} skipped: no --vgg-weights and no --deeproad-standin given")
                return None
            return params | extra
        if kind in cfg.monitor_epochs:
            params["epochs"] = cfg.monitor_epochs[kind]
        return params | {"samples_per_epoch": cfg.samples_per_epoch}

    def fitted(self, study: StudyContext, kind: str, monitors: dict[str, Any]) -> Any | None:
        from selforacle.monitors import load_monitor

        return load_monitor(study.monitor_file(kind)) if study.is_trained(kind) else None

    def frame_source(self, study: StudyContext, kind: str, monitor: Any, model: str) -> tuple[Path, tuple | None]:
        return study.monitor_file(kind), None


class PerDrivingModel(Family):
    """A white-box kind: one monitor per driving model, its values on the kind's common scale."""

    scores_frames = True

    def fitted(self, study: StudyContext, kind: str, monitors: dict[str, Any]) -> Any | None:
        from selforacle.study.whitebox import train_whitebox

        return train_whitebox(study, kind)

    def frame_source(self, study: StudyContext, kind: str, monitor: Any, model: str) -> tuple[Path, tuple | None]:
        monitor.member(model)  # a clear error when the kind has no monitor for this driving model
        return study.monitor_file(f"{kind}-{model}"), tuple(monitor.scale_[model])


class CrossFitted(Family):
    """Learnt from the labelled grid runs, cross-fitted by track; each run scored by the member that never saw it."""

    def score_stored(self, study: StudyContext, kind: str, monitors: dict[str, Any], ids: dict[str, int],
                     run_models: dict[str, str]) -> Any | None:
        from selforacle.study.forecasting import study_forecaster

        return study_forecaster(study, ids)  # timed within scoring; its training is in its cost

    def reloaded(self, study: StudyContext, kind: str, monitors: dict[str, Any]) -> Any | None:
        from selforacle.study.forecasting import load_study_forecaster

        return load_study_forecaster(study)


class Derived(Family):
    """Computed from other kinds' stored values, run by run, no frame decoded."""

    def parts(self, kind: str) -> tuple[str, ...]:
        """The kinds whose stored values this kind is computed from."""
        raise NotImplementedError

    def losses(self, kind: str, variant: Any, monitors: dict[str, Any], model: str, values: list[np.ndarray],
               misbehaviour: np.ndarray) -> np.ndarray:
        """One run's values from its parts' stored values of that run."""
        raise NotImplementedError

    def score_stored(self, study: StudyContext, kind: str, monitors: dict[str, Any], ids: dict[str, int],
                     run_models: dict[str, str]) -> Any | None:
        from selforacle.monitors.registry import display_name_of

        variant = monitors.get(kind)
        if variant is None:
            return None
        name = display_name_of(variant)
        part_names = [display_name_of(monitors[p]) for p in self.parts(kind)]
        for run, sid in ids.items():
            if study.store.is_done(score_key(name, run)):
                continue
            stored = [study.store.scores(p, [sid]) for p in part_names]
            started = time.perf_counter()
            loss = self.losses(kind, variant, monitors, run_models[run], [s["loss"].to_numpy() for s in stored],
                               stored[0]["misbehaviour"].to_numpy())
            with study.store.transaction():
                study.store.add_seconds(cost_key("score", name), time.perf_counter() - started)
                study.store.put_distances(sid, name, stored[0]["frame"].to_numpy(), loss)
                study.store.mark_done(score_key(name, run))
        return None


class Trend(Derived):
    """`<kind>-trend`: the trend of its base kind's stored values, each stream (restart to restart) on its own."""

    stage = 1

    def parts(self, kind: str) -> tuple[str, ...]:
        return (str(trend_base(kind)),)

    def fitted(self, study: StudyContext, kind: str, monitors: dict[str, Any]) -> Any | None:
        from selforacle.study.trends import trend_variant

        base = monitors.get(self.parts(kind)[0])
        return None if base is None else trend_variant(kind, base, study.cfg.trend_horizon)

    def losses(self, kind: str, variant: Any, monitors: dict[str, Any], model: str, values: list[np.ndarray],
               misbehaviour: np.ndarray) -> np.ndarray:
        from selforacle.study.trends import derived_losses

        return derived_losses(variant, monitors[self.parts(kind)[0]], model, values[0],
                              restart_segments(misbehaviour))


class Combination(Derived):
    """The standardised sum of a white-box trend and an autoencoder trend (`study.combination`)."""

    stage = 2

    def parts(self, kind: str) -> tuple[str, ...]:
        return COMBO_PARTS

    def fitted(self, study: StudyContext, kind: str, monitors: dict[str, Any]) -> Any | None:
        from selforacle.study.combination import Combination as Combined

        parts = self.parts(kind)
        return Combined(*(monitors[p] for p in parts)) if all(p in monitors for p in parts) else None

    def losses(self, kind: str, variant: Any, monitors: dict[str, Any], model: str, values: list[np.ndarray],
               misbehaviour: np.ndarray) -> np.ndarray:
        return variant.losses(*values)


def family_of(kind: str) -> Family:
    """The family object that fits, scores and reloads `kind`, from how its record says it is fitted."""
    fit = study_kind(kind).fit
    if fit == FIT_DERIVED:
        return Combination() if kind == COMBO else Trend()
    return {FIT_NOMINAL: Framed, FIT_PER_DRIVING_MODEL: PerDrivingModel, FIT_LABELLED_RUNS: CrossFitted}[fit]()


def closes_the_loop(kind: str) -> bool:
    """Whether the kind's family runs online (every family does, through `selforacle.study.online.monitor_for_run`:
    a white-box kind with the monitor of the run's driving model, the forecaster with the one that left the run's
    track out, a trend with its streaming trend, `combo` with both its parts)."""
    return family_of(kind).closes_the_loop
