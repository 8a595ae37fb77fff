"""The white-box kinds in the study: one monitor per driving model, each model's scores on one common scale.

A white-box kind (`mcdropout`, `ensemble`, `attention`, `attention-derivative`) has one monitor file per driving
model (monitors/<kind>-<model>.pt), calibrated on the study's collected nominal frames as that model sees them;
each run is scored by the monitor of the model that drove it (`ByDrivingModel.for_model`). Each model's scores
are put on one common scale before they are stored: z = (s - median) / (theta(0.05) - median) of that model's own
calibration scores, so 0 is a typical nominal frame and 1 its own 5% threshold for every model; the kind's
thresholds are conformal over the pooled z of all models' calibration scores. (Without this the total AUC would
mostly compare the models' variance scales.) z is linear in s, so the causal mean of z is z of the causal mean.

Study settings (`STUDY_PARAMS`) bound the cost on ~290k frames: see benchmarks/results-whitebox.md.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from selforacle.errors import DataError
from selforacle.evaluation.step_keys import cost_key, monitor_key
from selforacle.logs import show_progress
from selforacle.monitors.registry import spec
from selforacle.study.context import StudyContext
from selforacle.study.kinds import REFERENCE_EPSILON
from selforacle.threshold import DEFAULT_EPSILONS, conformal_fit, fit_gamma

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


class MadeOfParts:
    """Base of an online monitor made of other monitors: the interface `online.monitor_for_run` calls besides
    `threshold`, `filter_k_` and `stream`."""

    #: Its parts read frames only (a white-box kind, a combination) and are scored frame by frame.
    reads_telemetry = False
    scores_recordings = False

    def online_parts(self) -> list[Any]:
        """The monitors it is made of."""
        return []

    def onnx_parts(self) -> dict[str, Any]:
        """No network of its own for onnxruntime: its parts have theirs (`online.on_scoring_runtime`)."""
        return {}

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

    # a forecaster fold reads the telemetry and scores whole recordings; a white-box kind's member does neither
    @property
    def reads_telemetry(self) -> bool:
        return bool(self.member.reads_telemetry)

    @property
    def scores_recordings(self) -> bool:
        return bool(self.member.scores_recordings)

    def score(self, frames: np.ndarray, groups: np.ndarray | None = None) -> np.ndarray:
        return self.owner.normalise(self.model, self.member.score(frames, groups))

    def score_recording(self, folder: Any) -> np.ndarray:
        """A member that scores whole recordings (`scores_recordings`): its values of one, on the common scale."""
        return self.owner.normalise(self.model, self.member.score_recording(folder))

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


def train_whitebox(study: StudyContext, kind: str) -> ByDrivingModel:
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
                study.store.add_seconds(cost_key("train", kind.upper()), fit_s)
                study.store.put_monitor(name.upper(), monitor.kind, file=str(path), params=monitor.get_params(),
                                        gamma=monitor.gamma_.to_dict(), filter_k=monitor.filter_k_)
                study.store.mark_done(monitor_key(name), name=name.upper())
        members[model] = load_monitor(path)
    return ByDrivingModel(kind, members)
