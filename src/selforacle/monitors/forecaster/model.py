"""The `forecaster` monitor kind: a supervised monitor that predicts, per frame, the probability that a
misbehaviour starts within the labelling's horizon (the frame lies in an anomalous window: `reaction` to
`reaction + window` frames before a misbehaviour), learnt from recorded runs of one driving model that carry the
simulator's misbehaviour column.

Inputs are what the car knows up to the frame (`features`): the camera frame's statistics, the
telemetry, optionally the road's curvature ahead on its route map (source `route`) and other monitors' values
(`inputs`), each with its recent history. Two learners:

* `hgb`: scikit-learn's HistGradientBoostingClassifier over all features;
* `fusion`: late fusion (Kuhn et al., IEEE T-ITS 2022): one boosted model over the image features, one over the
  state (telemetry, route and input monitors), their probabilities averaged.

Both are stored as plain tree arrays (`trees.TreeArrays`), so the file loads without code. Positive frames are
those of anomalous windows, negatives those of normal windows (`selforacle.labels.label_run`); the other
frames (misbehaviour, healing, the reaction period) are not trained on. The nominal runs are not trained on: the
threshold is fitted on the forecaster's values on them, as every kind's is on nominal driving.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from selforacle.data.recordings import load_frames, read_recording
from selforacle.errors import DataError
from selforacle.labels import label_run
from selforacle.monitors.base import LABELLED_RUNS, Monitor
from selforacle.monitors.forecaster.features import (
    SOURCES,
    History,
    TelemetryState,
    base_names,
    check_inputs,
    feature_names,
    image_stats,
    source_columns,
    telemetry_rows,
)
from selforacle.monitors.forecaster.route import Odometer, Route, route_rows
from selforacle.monitors.forecaster.trees import TreeArrays
from selforacle.provenance import stamp
from selforacle.restarts import restart_segments

LEARNERS: tuple[str, ...] = ("hgb", "fusion")
#: The default learner from the camera and the telemetry: on the 2026-12-18-b study (90 runs, leave one track out,
#: strict) late fusion gave AUC-PRC 0.210 [0.155, 0.279] against boosting's 0.178 [0.128, 0.247], and fewer
#: nominal alarms (benchmarks/results-forecaster.md).
DEFAULT_LEARNER = "fusion"
#: The default learner once the route map is an input: on the same runs boosting gave AUC-PRC 0.367 [0.297, 0.441]
#: against late fusion's 0.301 [0.245, 0.367] (benchmarks/results-forecaster-route-only.md).
ROUTE_LEARNER = "hgb"


def default_learner(sources: tuple[str, ...] | list[str]) -> str:
    """The learner that measured best for these input sources."""
    return ROUTE_LEARNER if "route" in sources else DEFAULT_LEARNER


NOMINAL = "nominal"


@dataclass
class RunData:
    """One run as the forecaster learns from it: its base rows (`base_names` order) and, kept apart from them, the
    labels and where the run comes from (never inputs)."""

    name: str
    base: np.ndarray  # (n, d) image statistics, telemetry, input monitors' values
    misbehaviour: np.ndarray  # (n,) 0/1, label only
    condition: str = ""
    track: str = ""
    model: str = ""
    extra: dict[str, np.ndarray] = field(default_factory=dict)  # privileged references (intensity, cte), never inputs
    #: `History.run(base)`, kept once computed (a cross-fit reads each run in many folds).
    history_: np.ndarray | None = field(default=None, repr=False, compare=False)

    def __len__(self) -> int:
        return len(self.base)


def run_meta(folder: Path) -> dict[str, Any]:
    """The run.json of a grid recording ({} when absent)."""
    marker = folder / "run.json"
    try:
        return json.loads(marker.read_text()) if marker.is_file() else {}
    except (OSError, ValueError):
        return {}


def run_route(folder: str | os.PathLike, given: str = "") -> Route:
    """The route a recording drove: `given` ('track[:direction]') or its run.json's track and direction."""
    if given:
        return Route.parse(given)
    meta = run_meta(Path(folder))
    if not meta.get("track"):
        raise DataError(f"{folder}: no run.json naming the track, so the route is unknown: give the route "
                        "(track[:direction]) or train without the source 'route'")
    return Route(str(meta["track"]), str(meta.get("direction") or "normal"))


def load_run(folder: str | os.PathLike, scores: dict[str, np.ndarray] | None = None,
             inputs: tuple[str, ...] = (), route: Route | None = None, fps: float = 12.0) -> RunData:
    """A recording folder as `RunData`: every centre frame decoded once, `route` (when given) adding the road's
    curvature ahead from the run's speed at `fps`, `scores` (monitor name -> per-row values) giving the input
    monitors' columns. Needs the misbehaviour column to train; scoring works without it."""
    folder = Path(folder)
    rec = read_recording(folder)
    stats, kept, _ = load_frames(rec, transform=image_stats)
    if len(kept) != len(rec):
        raise DataError(f"{folder}: {len(rec) - len(kept)} centre frames could not be read")
    log = rec.log
    streams = restart_segments(log.get("misbehaviour"), len(log))  # each restart begins a new stream, as online
    cols = [stats, telemetry_rows(log, streams)]
    if route is not None:
        cols.append(route_rows(route, log["speed"].to_numpy(dtype=np.float64), fps))
    scores = scores or {}
    for name in inputs:
        if name not in scores:
            raise DataError(f"{folder}: no values of input monitor {name!r}")
        v = np.asarray(scores[name], dtype=np.float64)
        if len(v) != len(rec):
            raise DataError(f"{folder}: {len(v)} values of {name!r} for {len(rec)} frames")
        cols.append(v[:, None])
    meta = run_meta(folder)
    mis = (pd.to_numeric(log["misbehaviour"], errors="coerce").fillna(0).to_numpy(dtype=np.int64)
           if "misbehaviour" in log else np.zeros(len(rec), dtype=np.int64))
    extra = {c: pd.to_numeric(log[c], errors="coerce").to_numpy(dtype=np.float64)
             for c in ("intensity", "cte") if c in log}
    condition = str(meta.get("condition", log["condition"].iloc[0] if "condition" in log and len(log) else ""))
    return RunData(folder.name, np.column_stack(cols), mis, condition, str(meta.get("track", "")),
                   str(meta.get("model", "")), extra)


def frame_targets(misbehaviour: np.ndarray, window: int, reaction: int, healing: int) -> np.ndarray:
    """Per frame: 1 in an anomalous window, 0 in a normal one, NaN elsewhere (not trained on)."""
    labels = label_run(np.asarray(misbehaviour), window=window, reaction=reaction, healing=healing)
    y = np.full(labels.n_frames, np.nan)
    for first, last, anomalous in zip(labels.first, labels.last, labels.anomalous, strict=True):
        y[first:last + 1] = 1.0 if anomalous else 0.0
    return y


def fit_trees(X: np.ndarray, y: np.ndarray, *, seed: int, max_iter: int, rate: float, leaves: int) -> TreeArrays:
    """A HistGradientBoostingClassifier fitted on (X, y), copied into tree arrays (no sample weights: with them
    scikit-learn's fit is ten times slower; the negatives are thinned instead, see `negative_stride`)."""
    from sklearn.ensemble import HistGradientBoostingClassifier

    if len(np.unique(y)) < 2:
        raise DataError("the training runs hold no anomalous window (no misbehaviour to learn) or no normal one")
    # leaves of at least a fifth of the positive frames (5 .. 80): a few labelled failures cannot grow fine trees
    min_leaf = int(np.clip(int((y == 1).sum()) // 5, 5, 80))
    model = HistGradientBoostingClassifier(max_iter=max_iter, learning_rate=rate, max_leaf_nodes=leaves,
                                           min_samples_leaf=min_leaf, l2_regularization=1.0, max_bins=63,
                                           early_stopping=False, random_state=seed)
    model.fit(X, y.astype(np.int64))
    return TreeArrays.from_sklearn(model)


@dataclass
class Learner:
    """One or more tree models over column subsets of the feature matrix; their probabilities are averaged."""

    parts: list[tuple[np.ndarray, TreeArrays]]

    def predict(self, X: np.ndarray) -> np.ndarray:
        return np.mean([trees.predict_proba(X[:, cols]) for cols, trees in self.parts], axis=0)

    def to_state(self) -> list[dict[str, Any]]:
        import torch

        return [{"columns": torch.from_numpy(cols.copy()), "trees": trees.to_state()} for cols, trees in self.parts]

    @classmethod
    def from_state(cls, state: list[dict[str, Any]], n_features: int) -> Learner:
        parts = []
        for part in state:
            cols = part["columns"].numpy().astype(np.int64)
            if len(cols) and (cols.min() < 0 or cols.max() >= n_features):
                raise DataError("forecaster file: a learner reads a feature that does not exist")
            trees = TreeArrays.from_state(part["trees"])
            if trees.n_features != len(cols):
                raise DataError("forecaster file: a tree model's feature count does not match its columns")
            parts.append((cols, trees))
        return cls(parts)


class Forecaster(Monitor):
    """Supervised misbehaviour forecaster of one driving model; higher = a misbehaviour more likely soon."""

    kind = "forecaster"
    trained_on = LABELLED_RUNS  # learnt from labelled runs of any condition; scores a recording with its telemetry
    reads_telemetry = True
    scores_recordings = True

    def __init__(self, *, driving_model: str = "dave2", learner: str = DEFAULT_LEARNER, inputs: tuple[str, ...] = (),
                 sources: tuple[str, ...] = ("image", "telemetry", "scores"), window: int = 30, reaction: int = 50,
                 healing: int = 60, max_iter: int = 120, boost_rate: float = 0.05, max_leaf_nodes: int = 8,
                 negative_stride: int = 3, route: str = "", fps: float = 12.0,
                 cross_track_calibration: bool = False, **kwargs: Any) -> None:
        kwargs.setdefault("augment", False)
        kwargs.setdefault("epochs", 1)
        kwargs.setdefault("calibration_split", 0.0)
        # its nominal runs come from other roads than those it will watch: bound every run's rate, not the mixture's
        kwargs.setdefault("threshold_method", "conformal-per-run")
        super().__init__(**kwargs)
        self.driving_model = driving_model
        self.learner = learner
        self.inputs = tuple(inputs)
        self.sources = tuple(sources)
        self.window, self.reaction, self.healing = window, reaction, healing
        self.max_iter, self.boost_rate, self.max_leaf_nodes = max_iter, boost_rate, max_leaf_nodes
        self.negative_stride = negative_stride
        self.route = route  # 'track[:direction]' of the road driven online (a recording's run.json names its own)
        self.fps = fps
        self.cross_track_calibration = cross_track_calibration

    @property
    def uses_route(self) -> bool:
        return "route" in self.sources

    def for_run(self, model: str, track: str | None = None, direction: str = "normal") -> Forecaster:
        """What watches a run on `track` in `direction`: itself, driving that route when it reads the route map."""
        if self.uses_route and track is not None:
            self.set_route(f"{track}:{direction}")
        return self

    def set_route(self, route: str) -> Forecaster:
        """Drive `route` ('track[:direction]') from its start: the streams that follow share one odometer, so a
        restart (a new stream) keeps the car's place on the route."""
        Route.parse(route)
        self.route = route
        self.odometer_ = Odometer(self.fps)
        return self

    # -- checks and features ----------------------------------------------------------------------------------
    def _check_params(self) -> None:
        super()._check_params()
        self.inputs = check_inputs(self.inputs)
        if self.learner not in LEARNERS:
            raise DataError(f"learner must be one of {', '.join(LEARNERS)}, got {self.learner!r}")
        if not self.sources or set(self.sources) - set(SOURCES):
            raise DataError(f"sources must be a non-empty subset of {', '.join(SOURCES)}, got {self.sources!r}")
        if self.sources == ("scores",) and not self.inputs:
            raise DataError("sources 'scores' alone needs input monitors (inputs)")
        if not (isinstance(self.fps, int | float) and self.fps > 0):
            raise DataError(f"fps must be a positive frame rate, got {self.fps!r}")
        if self.route:
            Route.parse(self.route)  # an unknown track or direction is refused here

    @property
    def feature_names_(self) -> list[str]:
        return feature_names(base_names(self.inputs, self.uses_route))

    def features(self, run: RunData) -> np.ndarray:
        """All features of every frame of one run."""
        expected = len(base_names(self.inputs, self.uses_route))
        if run.base.shape[1] != expected:
            raise DataError(f"{run.name}: {run.base.shape[1]} base values per frame, this forecaster reads {expected}"
                            f" (inputs {', '.join(self.inputs) or 'none'}, route "
                            f"{'yes' if self.uses_route else 'no'})")
        if run.history_ is None:
            run.history_ = History.run(run.base, restart_segments(run.misbehaviour, len(run.base)))
        return run.history_

    def preprocess(self, frame: np.ndarray) -> np.ndarray:
        """Raw RGB frame -> its image statistics (what the forecaster reads of a frame)."""
        return image_stats(frame)

    # -- training ---------------------------------------------------------------------------------------------
    def targets(self, run: RunData) -> np.ndarray:
        """Per frame of a labelled run: 1 (anomalous window), 0 (normal window) or NaN (not trained on)."""
        return frame_targets(run.misbehaviour, self.window, self.reaction, self.healing)

    def _training_matrix(self, runs: list[RunData]) -> tuple[np.ndarray, np.ndarray]:
        xs, ys = [], []
        for run in runs:
            y = self.targets(run)
            keep = np.isfinite(y)
            neg = np.flatnonzero(keep & (y == 0))
            keep[neg[np.arange(len(neg)) % max(1, int(self.negative_stride)) != 0]] = False  # thin the negatives
            xs.append(self.features(run)[keep])
            ys.append(y[keep])
        return np.concatenate(xs), np.concatenate(ys)

    def _fit_learner(self, runs: list[RunData]) -> tuple[Learner, np.ndarray]:
        """The tree models of this forecaster's learner fitted on labelled `runs`, and the targets they learnt."""
        X, y = self._training_matrix(runs)
        names = self.feature_names_
        boost = {"seed": self.seed, "max_iter": int(self.max_iter), "rate": float(self.boost_rate),
                 "leaves": int(self.max_leaf_nodes)}
        if self.learner == "hgb":
            chosen = source_columns(names, self.sources)
            return Learner([(chosen, fit_trees(X[:, chosen], y, **boost))]), y
        state = [s for s in ("telemetry", "route", "scores") if s in self.sources]
        groups = [g for g in (["image"] if "image" in self.sources else [], state) if g]
        parts = []
        for group in groups:
            cols = source_columns(names, group)
            if len(cols):
                parts.append((cols, fit_trees(X[:, cols], y, **boost)))
        return Learner(parts), y

    def _calibration_values(self, run: RunData, runs: list[RunData], by_track: dict[str, Learner]) -> np.ndarray:
        """A nominal run's values for the threshold: the fitted learner's. With `cross_track_calibration` (off by
        default), when the labelled runs hold another track than the run's, they come from a learner fitted on the
        labelled runs of the other tracks only, on a track it never learnt. Measured on the 90 runs of the
        2026-12-18-d study (recorded by commit fa38450) it raised the held-out nominal alarm rate at epsilon 0.05
        from 7.3% to 10.3%: that learner, fitted on fewer runs, gives values on another scale than the forecaster's
        own."""
        if self.cross_track_calibration and run.track:
            others = [r for r in runs if r.track and r.track != run.track]
            if others and any(r.misbehaviour.any() for r in others):
                if run.track not in by_track:  # one learner per held-back track, shared by its nominal runs
                    by_track[run.track] = self._fit_learner(others)[0]
                return by_track[run.track].predict(self.features(run))
        return self.score_run(run)

    def fit_runs(self, runs: list[RunData], nominal: list[RunData], *,
                 epsilons: tuple[float, ...] | None = None) -> Forecaster:
        """Learn from `runs` (labelled, any condition), then fit the threshold on the values of `nominal` runs."""
        from selforacle.threshold import DEFAULT_EPSILONS

        self._check_params()
        if not runs:
            raise DataError("the forecaster needs labelled runs to learn from")
        if not nominal:
            raise DataError("the forecaster needs nominal runs to fit its threshold on")
        started = time.perf_counter()
        self.learner_, y = self._fit_learner(runs)
        fit_s = time.perf_counter() - started
        values, groups_, by_track = [], [], {}
        for i, run in enumerate(nominal):
            v = self._calibration_values(run, runs, by_track)
            values.append(v)
            groups_.append(np.full(len(v), i, dtype=np.int64))
        nominal_values = np.concatenate(values)
        if np.ptp(nominal_values) == 0:
            raise DataError(f"the forecasts of all {len(nominal_values)} nominal frames are equal: the labelled runs "
                            "hold too few failures to learn from")
        self._calibrate(nominal_values, np.concatenate(groups_), epsilons or DEFAULT_EPSILONS)
        self.provenance_ = stamp(self.seed)
        self.training_ = {
            "frames": int(sum(len(r) for r in runs)), "runs": len(runs), "training_frames": int(len(y)),
            "positive_frames": int((y == 1).sum()), "calibration_frames": int(sum(len(r) for r in nominal)),
            "calibration_runs": len(nominal), "extra_training_frames": 0, "gamma_fitted_on": "nominal runs",
            "calibration_error_mean": float(np.nanmean(np.concatenate(values))), "fit_seconds": fit_s,
            "training_runs": [r.name for r in runs], "nominal_runs": [r.name for r in nominal],
            "driving_model": self.driving_model, "learner": self.learner,
            "threshold_values": "cross-track" if self.cross_track_calibration else "the fitted learner's",
        }
        return self

    def fit(self, frames: np.ndarray, groups: np.ndarray | None = None, **kwargs: Any) -> Monitor:
        raise DataError("the forecaster learns from labelled runs, not from nominal frames alone: use "
                        "`selforacle monitor train --kind forecaster --data RUN ...` (or Forecaster.fit_runs)")

    def _fit(self, frames: np.ndarray, groups: np.ndarray, progress: bool) -> dict[str, Any]:
        raise DataError("use Forecaster.fit_runs")

    # -- scoring ----------------------------------------------------------------------------------------------
    def score_run(self, run: RunData) -> np.ndarray:
        """Per-frame forecast of one run (the raw value; `apply_filter`/the oracle filter it as any kind's)."""
        return self.learner_.predict(self.features(run))

    def _score(self, frames: np.ndarray, groups: np.ndarray) -> np.ndarray:
        raise DataError("the forecaster scores a recording (frames and telemetry): use score_recording or score_run")

    def score_recording(self, folder: str | os.PathLike, scores: dict[str, np.ndarray] | None = None) -> np.ndarray:
        """Per-frame forecast of every frame of a recording folder (`scores`: the input monitors' values)."""
        self._check_fitted()
        self.check_recording(folder)
        route = run_route(folder, self.route) if self.uses_route else None
        return self.score_run(load_run(folder, scores, self.inputs, route, self.fps))

    def check_recording(self, folder: str | os.PathLike) -> None:
        """DataError when the recording's run.json names another driving model than this forecaster's."""
        named = run_meta(Path(folder)).get("model")
        if isinstance(named, str) and named != self.driving_model:
            raise DataError(f"{folder} was driven by {named}; this forecaster forecasts {self.driving_model}: "
                            f"train one for {named}")

    def _stream(self) -> ForecastStream:
        return ForecastStream(self)

    # -- file -------------------------------------------------------------------------------------------------
    def _state_dict(self) -> dict[str, Any]:
        return {"learner": self.learner_.to_state(), "feature_names": list(self.feature_names_)}

    def _load_state_dict(self, state: dict[str, Any]) -> None:
        names = list(state["feature_names"])
        if names != self.feature_names_:
            raise DataError("forecaster file: its feature names do not match its parameters")
        self.learner_ = Learner.from_state(state["learner"], len(names))

    def info(self) -> dict[str, Any]:
        details = super().info()
        details["forecaster"] = {"learner": self.learner, "inputs": list(self.inputs), "sources": list(self.sources),
                                 "features": len(self.feature_names_), "route": self.route or None}
        return details


class ForecastStream:
    """Online forecast: one frame, the telemetry (speed now, the last command) and the input monitors' values."""

    def __init__(self, monitor: Forecaster) -> None:
        self.monitor = monitor
        self.telemetry = TelemetryState()
        self.history = History(len(base_names(monitor.inputs, monitor.uses_route)))
        self.route: Route | None = None
        if monitor.uses_route:
            if not monitor.route:
                raise DataError("this forecaster reads the route: set its route ('track[:direction]', "
                                "Forecaster.set_route) before streaming")
            self.route = Route.parse(monitor.route)
            if getattr(monitor, "odometer_", None) is None:
                monitor.odometer_ = Odometer(monitor.fps)
            self.odometer = monitor.odometer_

    def push(self, frame: np.ndarray, telemetry: dict[str, float] | None = None,
             scores: dict[str, float] | None = None) -> float | None:
        m = self.monitor
        if telemetry is None:
            raise DataError("the forecaster's stream needs the telemetry of each frame (speed, last command)")
        scores = scores or {}
        extra = [float(scores.get(n, np.nan)) for n in m.inputs]
        row = self.telemetry.push(telemetry)
        ahead = (self.route.curvature_ahead(np.array([self.odometer.push(float(self.telemetry.prev_speed))]))[0]
                 if self.route is not None else np.zeros(0))
        base = np.concatenate([image_stats(frame), row, ahead, np.asarray(extra)])
        value = float(m.learner_.predict(self.history.push(base)[None])[0])
        return value if np.isfinite(value) else None
