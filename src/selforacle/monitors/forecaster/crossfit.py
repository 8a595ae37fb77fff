"""The forecaster's cross-fit: per driving model, folds such that no run is scored by a forecaster that saw it.

* leave one track out (`folds(..., "track")`): per model and track T, train on the model's runs of the other
  tracks (every unexpected condition; their nominal runs give the threshold), score the model's runs of T (with
  more than `MAX_FOLDS` tracks, `MAX_FOLDS` groups of tracks);
* leave one condition out (`folds(..., "condition")`): per model and condition C, train on the other conditions'
  runs of every track (the nominal runs give the threshold), score the runs of C.

`check_fold` refuses a fold whose scored runs overlap its training or threshold runs (or, leaving a track out,
share a track with them); `provenance` says which runs trained which forecaster. The run data (frame statistics,
telemetry, with the route the road's curvature ahead, the input monitors' stored values) are read once per run
(`StudyData`). It needs a study's results store and recordings, not the study itself: training, storing and
scoring the study's folds is `selforacle.study.forecasting`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from selforacle.errors import DataError
from selforacle.fileio import replacing
from selforacle.monitors.forecaster.features import IMAGE_NAMES, TELEMETRY_NAMES
from selforacle.monitors.forecaster.model import NOMINAL, Forecaster, RunData, load_run, run_route
from selforacle.monitors.forecaster.route import route_rows

SCHEMES: tuple[str, ...] = ("track", "condition")


@dataclass(frozen=True)
class StudyRun:
    """One grid run of a study: its name (recording folder), setting id and grid cell."""

    name: str
    setting_id: int
    model: str
    track: str
    condition: str
    recording: str


@dataclass
class Fold:
    """One forecaster of a cross-fit: the runs it learns from, those its threshold comes from, those it scores."""

    model: str
    scheme: str
    held_out: str
    train: list[str]
    nominal: list[str]
    test: list[str]
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return fold_name(self.model, self.held_out)


#: The study kind (one file per driving model and held-out track: monitors/forecaster-<model>-without-<track>.pt).
KIND = "forecaster"
#: The held-out label of the fold that learns from every training track and scores the fresh roads.
FRESH = "fresh"
#: Leave one track out up to this many training tracks; with more, this many folds over tracks.
MAX_FOLDS = 6


def track_token(track: str) -> str:
    """A track as part of a file name: road:7 -> road7."""
    return track.replace(":", "")


def track_groups(tracks: Sequence[str]) -> list[tuple[str, ...]]:
    """The held-out tracks of each fold: one track a fold (leave one out) up to MAX_FOLDS tracks, else MAX_FOLDS
    groups, the sorted tracks dealt out in turn."""
    ordered = sorted(set(tracks))
    if len(ordered) <= MAX_FOLDS:
        return [(t,) for t in ordered]
    return [tuple(ordered[i::MAX_FOLDS]) for i in range(MAX_FOLDS)]


def held_out_label(group: Sequence[str]) -> str:
    """The label of a fold that holds out `group` (its tracks joined by '+')."""
    return "+".join(track_token(t) for t in group)


def fold_name(model: str, held_out: str) -> str:
    """The monitor file name of the forecaster of `model` that left `held_out` out (a `held_out_label`), or, for
    FRESH, the one that learnt from every training track."""
    return f"{KIND}-{model}-all-tracks" if held_out == FRESH else f"{KIND}-{model}-without-{held_out}"


def study_runs(store: Any, out: Path) -> list[StudyRun]:
    """The grid runs a study's results store knows, with their recording folders."""
    settings = store.settings()
    runs = []
    for row in settings.to_dict("records"):
        rec = (row.get("info") or {}).get("recording")
        if not rec:
            continue
        runs.append(StudyRun(Path(rec).name, int(row["id"]), str(row["model"]), str(row["track"]),
                             str(row["condition"]), str(Path(out) / rec)))
    if not runs:
        raise DataError(f"{out}: the study stores no grid runs")
    return runs


def folds(runs: Sequence[StudyRun], scheme: str, models: Sequence[str] | None = None,
          fresh: Sequence[str] = (), extra: Sequence[StudyRun] = ()) -> list[Fold]:
    """Every fold of `scheme` ('track' or 'condition') for each driving model of `runs` (or of `models`).

    Runs of the `fresh` tracks are never learnt from nor calibrated on: with 'track', one more fold per model
    (FRESH) learns from every other track and scores them; with 'condition' they are left out. `extra` runs
    (another study's, 'track' only) are learnt from and calibrated on by every fold whose scored tracks they
    avoid, and never scored."""
    if scheme not in SCHEMES:
        raise DataError(f"unknown cross-fit scheme {scheme!r}; choose from {', '.join(SCHEMES)}")
    if extra and scheme != "track":
        raise DataError("another study's runs join only the leave-one-track-out folds")
    out = []
    for model in models or sorted({r.model for r in runs}):
        mine = [r for r in runs if r.model == model and r.track not in fresh]
        new = [r.name for r in runs if r.model == model and r.track in fresh]
        theirs = [r for r in extra if r.model == model and r.track not in fresh]
        if scheme == "track":
            for group in track_groups([r.track for r in mine]):
                rest = [r for r in (*mine, *theirs) if r.track not in group]
                out.append(Fold(model, scheme, held_out_label(group),
                                [r.name for r in rest if r.condition != NOMINAL],
                                [r.name for r in rest if r.condition == NOMINAL],
                                [r.name for r in mine if r.track in group]))
            if new:
                out.append(Fold(model, scheme, FRESH, [r.name for r in (*mine, *theirs) if r.condition != NOMINAL],
                                [r.name for r in (*mine, *theirs) if r.condition == NOMINAL], new))
        else:
            for condition in sorted({r.condition for r in mine} - {NOMINAL}):
                out.append(Fold(model, scheme, condition,
                                [r.name for r in mine if r.condition not in (condition, NOMINAL)],
                                [r.name for r in mine if r.condition == NOMINAL],
                                [r.name for r in mine if r.condition == condition]))
    for fold in out:
        check_fold(fold, [*runs, *extra])
    return out


def check_fold(fold: Fold, runs: Sequence[StudyRun]) -> None:
    """DataError when a fold's scored runs overlap the runs it learnt from or was calibrated on (or, leaving a track
    out, share a track with them), or when a run of another driving model is in it."""
    by_name = {r.name: r for r in runs}
    seen = set(fold.train) | set(fold.nominal)
    if seen & set(fold.test):
        raise DataError(f"{fold.name}: scores runs it was fitted on: {sorted(seen & set(fold.test))}")
    if any(by_name[n].model != fold.model for n in (*seen, *fold.test)):
        raise DataError(f"{fold.name}: holds a run of another driving model")
    if fold.scheme == "track":
        if {by_name[n].track for n in seen} & {by_name[n].track for n in fold.test}:
            raise DataError(f"{fold.name}: a training run shares a track with a scored run")
    elif {by_name[n].condition for n in fold.train} & {by_name[n].condition for n in fold.test}:
        raise DataError(f"{fold.name}: a training run shares a condition with a scored run")


#: The cached base rows' version (v2: the telemetry rows begin again at each restart); an older file is not read.
CACHE_VERSION = "v2"


class StudyData:
    """Each run's `RunData` (frame statistics, telemetry, with `route` the road's curvature ahead, the input
    monitors' stored values), read once; `cache` keeps the frame statistics and telemetry between invocations as
    .npz files."""

    def __init__(self, store: Any, runs: Sequence[StudyRun], inputs: Sequence[str] = (),
                 cache: Path | None = None, route: bool = False, fps: float = 12.0,
                 shared: Mapping[str, Path] | None = None) -> None:
        self.store, self.runs = store, {r.name: r for r in runs}
        self.inputs = tuple(inputs)
        self.route, self.fps = route, fps
        self.cache = Path(cache) if cache else None
        #: Other studies' caches, read and never written: the run 'LABEL/NAME' is NAME in shared[LABEL].
        self.shared = {label: Path(p) for label, p in (shared or {}).items()}
        if self.shared and self.inputs:
            raise DataError("another study's runs have no stored values of this study's input monitors")
        self._data: dict[str, RunData] = {}
        self.read_seconds = 0.0

    def stored_scores(self, run: StudyRun, n: int) -> dict[str, np.ndarray]:
        """The input monitors' stored per-frame values of a run, in frame order (display names: upper case)."""
        out = {}
        for name in self.inputs:
            df = self.store.scores(name.upper(), [run.setting_id]).sort_values("frame")
            if len(df) != n:
                raise DataError(f"{run.name}: {len(df)} stored values of {name.upper()} for {n} frames")
            out[name] = df["loss"].to_numpy(dtype=np.float64)
        return out

    def __getitem__(self, name: str) -> RunData:
        if name not in self._data:
            started = time.perf_counter()
            self._data[name] = self._read(self.runs[name])
            self.read_seconds += time.perf_counter() - started
        return self._data[name]

    def _cached(self, run: StudyRun) -> tuple[Path | None, Path | None]:
        """Where the run's rows are cached (None: nowhere) and where they are written (None: not written)."""
        label, _, name = run.name.rpartition("/")
        if label in self.shared:
            path = self.shared[label] / f"{name}.{CACHE_VERSION}.npz"
            return (path if path.is_file() else None), None
        path = self.cache / f"{run.name}.{CACHE_VERSION}.npz" if self.cache else None
        return (path if path is not None and path.is_file() else None), path

    def _read(self, run: StudyRun) -> RunData:
        found, path = self._cached(run)
        if found is not None:
            z = np.load(found, allow_pickle=False)
            data = RunData(run.name, z["base"], z["misbehaviour"], run.condition, run.track, run.model,
                           {k[6:]: z[k] for k in z.files if k.startswith("extra_")})
        else:
            data = load_run(run.recording)
            data.condition, data.track, data.model = run.condition, run.track, run.model
            if path is not None:
                path.parent.mkdir(parents=True, exist_ok=True)
                with replacing(path) as tmp, open(tmp, "wb") as fh:
                    np.savez(fh, base=data.base, misbehaviour=data.misbehaviour,
                             **{f"extra_{k}": v for k, v in data.extra.items()})
        if self.route:
            data = RunData(data.name, np.column_stack([data.base, self.route_rows(run, data)]), data.misbehaviour,
                           data.condition, data.track, data.model, data.extra)
        if self.inputs:
            extra = self.stored_scores(run, len(data))
            data = RunData(data.name, np.column_stack([data.base, *(extra[n][:, None] for n in self.inputs)]),
                           data.misbehaviour, data.condition, data.track, data.model, data.extra)
        return data

    def route_rows(self, run: StudyRun, data: RunData) -> np.ndarray:
        """The run's route base rows from its recorded speed (the telemetry's speed column) and the route its
        run.json names."""
        speed = data.base[:, len(IMAGE_NAMES) + TELEMETRY_NAMES.index("speed")]
        return route_rows(run_route(run.recording), speed, self.fps)


@dataclass
class CrossFit:
    """Scores of every run from the fold that held it out, with each fold's forecaster, threshold and cost."""

    scores: dict[str, np.ndarray]
    fold_of: dict[str, Fold]
    forecasters: dict[str, Forecaster]
    fit_seconds: float


def cross_fit(folds_: Sequence[Fold], data: StudyData, make: Callable[[str], Forecaster]) -> CrossFit:
    """Fit one forecaster per fold (`make(model)` builds it) and score its held-out runs."""
    scores, fold_of, fitted, total = {}, {}, {}, 0.0
    for fold in folds_:
        forecaster = make(fold.model)
        started = time.perf_counter()
        forecaster.fit_runs([data[n] for n in fold.train], [data[n] for n in fold.nominal])
        total += time.perf_counter() - started
        fold.info = {"fit_seconds": forecaster.training_["fit_seconds"],
                     "theta@0.05": float(forecaster.threshold(0.05)), "filter_k": int(forecaster.filter_k_)}
        fitted[fold.name] = forecaster
        for name in fold.test:
            scores[name] = forecaster.score_run(data[name])
            fold_of[name] = fold
    return CrossFit(scores, fold_of, fitted, total)


def provenance(folds_: Sequence[Fold]) -> list[dict[str, Any]]:
    """Which runs trained (and calibrated) which forecaster and which runs it scored."""
    return [{"forecaster": f.name, **asdict(f)} for f in folds_]
