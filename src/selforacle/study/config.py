"""What a study runs (`StudyConfig`) and the checks of its list options; read by the CLI and the orchestrator."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from selforacle.healing import TAKEOVER_S


def study_choices() -> tuple[str, ...]:
    """Every name `--monitors` accepts: the registry's kinds, the study's per-driving-model white-box kinds and
    the derived ones (trend variants, combo)."""
    from selforacle.monitors.registry import kinds
    from selforacle.study.kinds import DERIVED_KINDS, WHITEBOX_KINDS

    return tuple(dict.fromkeys((*kinds(), *WHITEBOX_KINDS, *DERIVED_KINDS)))


@dataclass
class StudyConfig:
    """What the study runs; `quick()` gives the reduced study of the demo and the smoke test."""

    out: Path
    models: tuple[str, ...] = ("dave2", "epoch", "chauffeur")
    tracks: tuple[str, ...] = ("lake", "jungle", "mountain")
    #: Fresh roads: driven by the same models under the same conditions and scored by every kind, but nothing is
    #: fitted on them (no learner, filter k or threshold); their results stand apart in the report.
    test_tracks: tuple[str, ...] = ()
    #: Other study folders whose training-track runs (of these driving models) the forecaster also learns from and
    #: calibrates on, never scores; a fold skips their runs of the tracks it scores.
    forecaster_data: tuple[Path, ...] = ()
    conditions: tuple[str, ...] | None = None  # None: the paper's eight
    #: Stressor conditions (`selforacle.sim.conditions.STRESSORS`) whose runs are added to `conditions`.
    stressors: tuple[str, ...] = ()
    #: None: the registry's study kinds (`monitors.study_kinds()`) and the derived defaults (`monitors_or_default`).
    monitors: tuple[str, ...] | None = None
    laps: int = 2
    collect_laps: int = 2
    max_seconds: float | None = None
    workers: int = 2
    #: Where collection and simulation jobs run: 'local' worker processes or 'ray' (see executors.py).
    executor: str = "local"
    address: str | None = None
    #: Where the driving models (simulations) and the monitors (batched scoring) run: 'torch', 'onnx'
    #: (onnxruntime, one thread per worker) or 'auto' (onnx when onnx and onnxruntime import).
    runtime: str = "auto"
    vgg_weights: str | None = None
    deeproad_standin: str | None = None
    monitor_epochs: dict[str, int] = field(default_factory=dict)
    #: Training samples drawn per epoch by each autoencoder (None: all); bounds training time on the full data.
    samples_per_epoch: int | None = 6000
    side_cameras: bool = True
    window: int = 30
    reaction: int = 50
    healing: int = 60
    #: Frames between the two means a trend variant (<kind>-trend) compares.
    trend_horizon: int = 60
    seed: int = 0
    quick: bool = False
    #: Closed-loop step (`selforacle.study.closed_loop`): the healing action ('slow', 'stop', 'handover'; None: no
    #: step), the monitor kinds (None: the best two by AUC-PRC plus DeepRoad; the references 'foresight' and
    #: 'condition' too) and the oracle's epsilons.
    closed_loop: str | None = None
    closed_loop_monitors: tuple[str, ...] | None = None
    closed_loop_epsilons: tuple[float, ...] = (0.05,)
    #: Driving models whose runs the closed loop drives again (None: every model of the study).
    closed_loop_models: tuple[str, ...] | None = None
    #: 'handover': the agent that takes over (any agent spec; 'expert' stands in for a human safety driver) and
    #: the time it needs to [s] (`selforacle.healing.TAKEOVER_S`).
    closed_loop_fallback: str = "expert"
    closed_loop_takeover_s: float = TAKEOVER_S

    @classmethod
    def quick_config(cls, out: Path, **overrides: Any) -> StudyConfig:
        """One track, one short lap per run, few monitor epochs: minutes on two cores."""
        base = {"tracks": ("lake",), "laps": 1, "collect_laps": 1, "max_seconds": 45.0, "quick": True,
                "samples_per_epoch": None,
                "side_cameras": False,
                "monitor_epochs": {"sae": 8, "dae": 6, "cae": 4, "vae": 6, "lstm": 3}}
        return cls(out=Path(out), **{**base, **overrides})

    def monitors_or_default(self) -> tuple[str, ...]:
        """`monitors`, else the registry's study kinds plus the derived defaults (trends, combo); the quick study
        leaves the white-box kinds out (each needs its driving models' passes over every frame)."""
        from selforacle.monitors.registry import study_kinds
        from selforacle.study.kinds import DEFAULT_DERIVED, WHITEBOX_KINDS

        if self.monitors:
            return tuple(self.monitors)
        if self.quick:
            return tuple(k for k in study_kinds() if k not in WHITEBOX_KINDS)
        return (*study_kinds(), *DEFAULT_DERIVED)

    def all_tracks(self) -> tuple[str, ...]:
        """The training tracks, then the fresh ones."""
        return (*self.tracks, *self.test_tracks)

    def conditions_or_all(self) -> tuple[str, ...]:
        """`conditions` (default: the paper's eight), then the `stressors` not among them."""
        from selforacle.sim.conditions import CONDITIONS

        return tuple(dict.fromkeys((*(self.conditions or CONDITIONS), *self.stressors)))


def parse_list(value: str | None, valid: Sequence[str], what: str) -> tuple[str, ...] | None:
    """'a,b' -> ('a', 'b'), each checked against `valid`."""
    from selforacle.errors import UnknownIdError

    if value is None:
        return None
    items = tuple(v.strip() for v in value.split(",") if v.strip())
    for item in items:
        if item not in valid:
            raise UnknownIdError(what, item, tuple(valid))
    return items
