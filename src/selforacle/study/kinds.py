"""The white-box kinds and the trend variants in the study (kept apart from study.py's steps).

- A white-box kind (`mcdropout`, `ensemble`, `attention`, `attention-derivative`) has one monitor file per
  driving model (monitors/<kind>-<model>.pt), calibrated on the study's collected nominal frames as
  that model sees them; each run is scored by the monitor of the model that drove it (`ByDrivingModel.for_model`).
- Each model's scores are put on one common scale before they are stored: z = (s - median) / (theta(0.05) -
  median) of that model's own calibration scores, so 0 is a typical nominal frame and 1 its own 5% threshold
  for every model; the kind's thresholds are conformal over the pooled z of all models' calibration scores.
  (Without this the total AUC would mostly compare the models' variance scales.) z is linear in s, so the
  causal mean of z is z of the causal mean.
- A trend variant `<kind>-trend` is not scored from frames: it is the trend (`selforacle.filters.trend`) of
  the stored raw scores of `<kind>`, recalibrated on that kind's stored calibration errors, so it costs nothing.
- What the study does with a kind (`study_kind`) comes from the registry's spec and the declarations of the
  kind's class (`Monitor.trained_on`, `trains_on_side_cameras`, `ranked`, `offers_trend`), never from its name.

Study settings (`STUDY_PARAMS`) bound the cost on ~290k frames: see benchmarks/results-whitebox.md.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from selforacle.errors import DataError
from selforacle.logs import show_progress
from selforacle.monitors.registry import spec, study_kinds, white_box_kinds
from selforacle.threshold import DEFAULT_EPSILONS, ConformalFit, conformal_fit, fit_gamma

#: The registry's white-box kinds (one monitor per driving model in the study).
WHITEBOX_KINDS = white_box_kinds()
TREND_SUFFIX = "-trend"
REFERENCE_EPSILON = 0.05
#: Study settings per white-box kind. The strides were raised (mcdropout 3 -> 12, ensemble 30 -> 60, attention
#: 24 -> 48, derivative 36 -> 72) so that the four kinds score ~290k frames in about 20 minutes on 2 cores (the
#: estimates are in benchmarks/results-whitebox.md); the causal filter carries each scored frame's value to the
#: frames after it (a 30-frame window holds 2-3 scored MC-Dropout frames). Chauffeur needs the features of a
#: scored frame's 9 predecessors, so its cost falls with the stride only once the stride exceeds its window.
#: The ensemble's members train one epoch of 2,000 samples (was two): on DAVE-2's runs two epochs gave no better
#: prediction (strict AUC-ROC 0.566 against 0.601, benchmarks/results-ensemble-budget.md), and one halves the
#: study's longest white-box step (Chauffeur's members).
STUDY_PARAMS: dict[str, dict[str, Any]] = {
    "mcdropout": {"passes": 32, "scope": "last", "score_stride": 12},
    "ensemble": {"members": 5, "member_epochs": 1, "member_samples_per_epoch": 2000, "score_stride": 60},
    "attention": {"map_score": "mean", "smoothgrad_samples": 4, "score_stride": 48},
    "attention-derivative": {"map_score": "derivative", "smoothgrad_samples": 4, "score_stride": 72},
}
QUICK_PARAMS: dict[str, dict[str, Any]] = {
    "mcdropout": {"passes": 8, "scope": "last", "score_stride": 2},
    "ensemble": {"members": 2, "member_epochs": 1, "member_samples_per_epoch": 200, "score_stride": 6},
    "attention": {"map_score": "mean", "smoothgrad_samples": 2, "score_stride": 12},
    "attention-derivative": {"map_score": "derivative", "smoothgrad_samples": 2, "score_stride": 12},
}


def base_kind(kind: str) -> str:
    """'attention-derivative' -> 'attention': the kind its class declares (what its files and the store name)."""
    return str(spec(kind).load().kind)


def trend_base(kind: str) -> str | None:
    """'lstm-trend' -> 'lstm': the kind a trend variant is derived from; None for a kind that is not a trend."""
    return kind[: -len(TREND_SUFFIX)] if kind.endswith(TREND_SUFFIX) else None


def closes_the_loop(kind: str) -> bool:
    """True for every study kind: each runs online through `selforacle.study.online.monitor_for_run` (a white-box
    kind with the monitor of the run's driving model, the forecaster with the one that left the run's track out,
    a trend with its streaming trend, `combo` with both its parts)."""
    return bool(kind)


#: How the study fits a kind (`StudyKind.fit`): once on the collected nominal frames, once per driving model
#: (white-box), from the labelled grid runs after scoring (the forecaster step), or from other kinds' stored values.
FIT_NOMINAL = "nominal"
FIT_PER_DRIVING_MODEL = "per-driving-model"
FIT_LABELLED_RUNS = "labelled-runs"
FIT_DERIVED = "derived"


@dataclass(frozen=True)
class StudyKind:
    """What the study does with one kind: how it is fitted, whether it trains on side-camera frames, whether it is
    ranked (a stand-in is not), whether the study scores it frame by frame."""

    id: str
    fit: str
    side_cameras: bool = False
    ranked: bool = True

    @property
    def scores_frames(self) -> bool:
        """Scored frame by frame from decoded recordings (the labelled-run and derived kinds are not)."""
        return self.fit in (FIT_NOMINAL, FIT_PER_DRIVING_MODEL)


def study_kind(kind: str) -> StudyKind:
    """The study's record of `kind`, from the registry's spec and its class's declarations (derived kinds: theirs)."""
    if kind in derived_kinds():
        return StudyKind(kind, FIT_DERIVED)
    from selforacle.monitors.base import LABELLED_RUNS

    s = spec(kind)
    cls = s.load()
    if s.white_box:
        fit = FIT_PER_DRIVING_MODEL
    else:
        fit = FIT_LABELLED_RUNS if cls.trained_on == LABELLED_RUNS else FIT_NOMINAL
    return StudyKind(kind, fit, side_cameras=bool(cls.trains_on_side_cameras), ranked=bool(cls.ranked))


@functools.cache
def trend_bases() -> tuple[str, ...]:
    """Kinds whose trend the study offers: the registry's study kinds whose class offers one (`offers_trend`), plain
    or white-box (score options other than the pixel error have no trend variant yet)."""
    return tuple(k for k in study_kinds()
                 if spec(k).load().offers_trend and (not spec(k).kwargs or k in WHITEBOX_KINDS))


def trend_kinds() -> tuple[str, ...]:
    """The trend variants `<kind>-trend` of `trend_bases`."""
    return tuple(f"{k}{TREND_SUFFIX}" for k in trend_bases())


def derived_kinds() -> tuple[str, ...]:
    """Study kinds computed from other kinds' stored values (no frame decoded): the trends and the combination."""
    return (*trend_kinds(), COMBO)


_LAZY = {"TREND_BASES": trend_bases, "TREND_KINDS": trend_kinds, "DERIVED_KINDS": derived_kinds}


def __getattr__(name: str) -> Any:
    """TREND_BASES, TREND_KINDS and DERIVED_KINDS, computed on first use: they read the kinds' classes."""
    if name in _LAZY:
        return _LAZY[name]()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def check_study_monitors(monitors: tuple[str, ...]) -> None:
    """A trend variant needs its base kind in the same study (its scores are derived from the base's); combo its parts."""
    if COMBO in monitors and not set(COMBO_PARTS) <= set(monitors):
        raise DataError(f"--monitors {COMBO} needs {' and '.join(COMBO_PARTS)} too (it combines their values)")
    for kind in monitors:
        base = trend_base(kind)
        if base is not None and base not in monitors:
            raise DataError(f"--monitors {kind} needs {base} too (its trend is derived from it)")


class MadeOfParts:
    """Base of an online monitor made of other monitors: the interface `online.monitor_for_run` calls besides
    `threshold`, `filter_k_` and `stream`."""

    def online_parts(self) -> list[Any]:
        """The monitors it is made of."""
        return []

    def match_offline_stride(self) -> None:
        """Nothing of its own: its parts (`online_parts`) match their offline strides."""
        return None


class ByDrivingModel:
    """One study kind over several driving models: each model's monitor, its scores on a common scale."""

    def __init__(self, kind: str, members: dict[str, Any]) -> None:
        if not members:
            raise DataError(f"no driving models for {kind}")
        preps = {m.preprocessing for m in members.values()}
        if len(preps) > 1:
            raise DataError(f"{kind}: the driving models' preprocessing differs ({preps}); one decode cannot serve them")
        self.kind = kind
        self.display_name = kind.upper()
        self.members = members
        self.scale_: dict[str, tuple[float, float]] = {}
        pooled, runs, first_run = [], [], 0
        for model, member in members.items():
            cal, groups = member.calibration_runs()
            a = float(np.median(cal))
            b = float(member.threshold(REFERENCE_EPSILON)) - a
            if not b > 0:
                b = float(cal.std()) or 1.0
            self.scale_[model] = (a, b)
            pooled.append((cal - a) / b)
            own = np.unique(groups, return_inverse=True)[1]  # this member's runs, numbered after the members' before
            runs.append(first_run + own)
            first_run += int(own.max()) + 1
        scores = np.concatenate(pooled)
        # per run when every member is thresholded so; the pooled conformal quantile otherwise
        methods = {m.threshold_method_ for m in members.values()}
        self.threshold_method_ = "conformal-per-run" if methods == {"conformal-per-run"} else "conformal"
        self.conformal_ = conformal_fit(self.threshold_method_, scores, np.concatenate(runs))
        self.gamma_shift_ = -float(scores.min()) + max(0.01 * float(scores.std()), 1e-12)
        self.gamma_ = fit_gamma(scores + self.gamma_shift_)  # shown in the report only; thresholds are conformal
        self.filter_k_ = max(int(m.filter_k_) for m in members.values())
        self.thresholds_ = self.conformal_.thresholds(DEFAULT_EPSILONS)

    @property
    def preprocessing(self):
        return next(iter(self.members.values())).preprocessing

    def preprocess(self, frame: np.ndarray) -> np.ndarray:
        return next(iter(self.members.values())).preprocess(frame)

    def threshold(self, epsilon: float) -> float:
        return self.conformal_.threshold(epsilon)

    def get_params(self) -> dict[str, Any]:
        return {"members": {m: mon.get_params() for m, mon in self.members.items()},
                "scale": {m: list(v) for m, v in self.scale_.items()}, "threshold_method": f"{self.threshold_method_} (pooled z)"}

    def member(self, model: str) -> Any:
        if model not in self.members:
            raise DataError(f"{self.kind} has no monitor for driving model {model!r} (has {', '.join(self.members)})")
        return self.members[model]

    def normalise(self, model: str, raw: np.ndarray) -> np.ndarray:
        a, b = self.scale_[model]
        return (np.asarray(raw, dtype=np.float64) - a) / b

    def raw(self, model: str, z: np.ndarray) -> np.ndarray:
        a, b = self.scale_[model]
        return np.asarray(z, dtype=np.float64) * b + a

    def for_model(self, model: str) -> _ForModel:
        """What scores a run driven by `model`: its model's monitor, scores on the common scale."""
        return _ForModel(self, model)

    def for_run(self, model: str, track: str | None = None, direction: str = "normal") -> Any:
        """What watches a run driven by `model` (on any track): `for_model(model)`."""
        return self.for_model(model)

    def score(self, frames: np.ndarray, groups: np.ndarray | None = None) -> np.ndarray:
        raise DataError(f"{self.kind} scores a run with the monitor of the model that drove it: use for_model(model)")


class _ForModel(MadeOfParts):
    """One driving model's monitor of a kind, on the kind's common scale: offline (`score`) and online (`stream`,
    `threshold`, `filter_k_`: what `OnlineOracle` reads, the kind's thresholds and filter)."""

    def __init__(self, owner: ByDrivingModel, model: str) -> None:
        self.owner, self.model = owner, model
        self.member = owner.member(model)
        self.filter_k_ = owner.filter_k_
        self.display_name = owner.display_name

    def score(self, frames: np.ndarray, groups: np.ndarray | None = None) -> np.ndarray:
        return self.owner.normalise(self.model, self.member.score(frames, groups))

    def threshold(self, epsilon: float) -> float:
        return self.owner.threshold(epsilon)

    def online_parts(self) -> list[Any]:
        return [self.member]

    def stream(self) -> _Scaled:
        return _Scaled(self.member.stream(), *self.owner.scale_[self.model])


class _Scaled:
    """An online stream's values as (value - a) / b (None stays None); a stream that reads the telemetry (the
    forecaster's) is given it."""

    def __init__(self, inner: Any, a: float, b: float) -> None:
        self.inner, self.a, self.b = inner, a, b
        self.needs_telemetry = bool(getattr(inner, "needs_telemetry", False))

    def push(self, frame: np.ndarray, *telemetry: Any) -> float | None:
        value = self.inner.push(frame, *telemetry)
        return None if value is None else (float(value) - self.a) / self.b


def whitebox_params(kind: str, model: str, *, seed: int, quick: bool, training_data: list[str]) -> dict[str, Any]:
    """Constructor parameters of `kind`'s monitor of driving model `model` in the study."""
    params = {**(QUICK_PARAMS if quick else STUDY_PARAMS)[kind], "driving_model": model, "seed": seed,
              "calibration_split": 0.5}
    if "training_data" in spec(kind).load()._param_names():  # a kind that trains on the study's own data
        params["training_data"] = training_data
    return params


def train_whitebox(study: Any, kind: str) -> ByDrivingModel:
    """Fit (or reuse) monitors/<kind>-<model>.pt for every driving model of the study; returns the kind.

    Calibration: the last 20% of each collected nominal recording (loaded: its last 40%, calibration split 0.5,
    so the first half of what is loaded is a no-op "training" part for kinds that do not train).
    """
    from selforacle.monitors import load_monitor, make
    from selforacle.monitors.pipeline import load_training_frames

    cfg = study.cfg
    members = {}
    for model in cfg.models:
        name = f"{kind}-{model}"
        path = study.monitor_file(name)
        if not study.is_trained(name):
            monitor = make(kind, **whitebox_params(kind, model, seed=cfg.seed, quick=cfg.quick,
                                                              training_data=[str(d) for d in study.collect_dirs]))
            data = load_training_frames(monitor, study.collect_dirs, fraction=(0.6, 1.0))
            study.log(f"calibrating {name} on {len(data.frames)} nominal frames")
            started = time.perf_counter()
            monitor.fit(data.frames, data.groups, progress=show_progress())
            fit_s = time.perf_counter() - started
            monitor.save(path)
            with study.store.transaction():
                study.store.add_seconds(f"cost/train/{kind.upper()}", fit_s)
                study.store.put_monitor(name.upper(), monitor.kind, file=str(path), params=monitor.get_params(),
                                        gamma=monitor.gamma_.to_dict(), filter_k=monitor.filter_k_)
                study.store.mark_done(f"monitor/{name}", name=name.upper())
        members[model] = load_monitor(path)
    return ByDrivingModel(kind, members)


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


#: The combination kind: the standardised sum of these two trend kinds' values (both must be in --monitors).
COMBO = "combo"
COMBO_PARTS = ("mcdropout-trend", "lstm-trend")
#: Derived kinds of the default full study: the trends of the best white-box kind and the best autoencoder in
#: a 24-run check on the mountain track, and their combination.
DEFAULT_DERIVED = (*COMBO_PARTS, COMBO)


def _filtered_calibration(monitor: Any) -> np.ndarray:
    """A fitted monitor's per-frame calibration values under its filter, NaN kept (aligned with its groups)."""
    from selforacle.monitors.base import trend_by_group

    e = monitor.calibration_errors_
    if monitor.filter != "trend":
        return e
    return trend_by_group(e, monitor.calibration_groups_, monitor.smooth_k_, int(monitor.trend_horizon),
                          int(monitor.trend_window))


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
        ae_values = _filtered_calibration(autoencoder)
        sums = []
        for model, member in whitebox.members.items():
            wb, ae = _tail_aligned(_filtered_calibration(member), member.calibration_groups_, ae_values,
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
