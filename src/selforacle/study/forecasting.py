"""The forecaster in a study: the study's leave-one-track-out forecasters trained (or reused), stored and their
held-out runs scored (`study_forecaster`), loaded back for the closed loop (`load_study_forecaster`), and the
study kind that watches each run with the member that never saw its track (`ByHeldOutTrack`).

The folds, their checks and the cross-fit itself are `selforacle.monitors.forecaster` (`folds`, `cross_fit`).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from selforacle.errors import DataError
from selforacle.evaluation.step_keys import cost_key, monitor_key, score_key
from selforacle.monitors.forecaster import (
    FRESH,
    KIND,
    MAX_FOLDS,
    Forecaster,
    StudyData,
    StudyRun,
    default_learner,
    fold_name,
    folds,
    held_out_label,
    provenance,
    study_runs,
    track_groups,
    track_token,
)
from selforacle.study.context import StudyContext
from selforacle.study.whitebox import ByDrivingModel

#: What the study's forecaster reads: the camera frame's statistics, the telemetry and the route map.
STUDY_SOURCES: tuple[str, ...] = ("image", "telemetry", "route")
#: Where a study keeps each run's frame statistics and telemetry (read once; a retraining reuses them).
FEATURES_DIR = "forecaster-features"
#: Parameters that, when a trained file differs in one, make the study train that forecaster again.
DEFINING = ("sources", "learner", "inputs", "window", "reaction", "healing", "fps", "cross_track_calibration",
            "threshold_method")


def study_params(cfg: Any, model: str) -> dict[str, Any]:
    """The parameters of the study's forecaster of `model`."""
    return {"driving_model": model, "seed": cfg.seed, "window": cfg.window, "reaction": cfg.reaction,
            "healing": cfg.healing, "sources": STUDY_SOURCES, "learner": default_learner(STUDY_SOURCES)}


def is_current(study: StudyContext, name: str, wanted: Forecaster, runs: Sequence[str] = ()) -> bool:
    """Whether the study's trained forecaster `name` was trained with the parameters the study now gives it and
    on `runs` (a file stored without its runs counts as trained on the study's own runs)."""
    from selforacle.monitors.base import read_monitor_file

    if not study.is_trained(name):
        return False
    stored = (study.store.step_info(monitor_key(name)) or {}).get("runs")
    if (sorted(stored) != sorted(runs)) if stored is not None else any("/" in r for r in runs):
        return False
    # the parameters as written in the file: one it lacks (an older file) counts as different
    have, want = read_monitor_file(study.monitor_file(name)).get("params", {}), wanted.get_params()
    return all(k in have and _same(have[k], want.get(k)) for k in DEFINING)


def other_study_runs(folders: Sequence[str | Path], models: Sequence[str],
                     own: Path) -> tuple[list[StudyRun], dict[str, Path]]:
    """The runs of other study folders the forecaster also learns from (`--forecaster-data`): each folder's
    training-track runs of `models`, named 'LABEL/RUN', and where each folder caches their rows (read only).
    DataError for a folder that is this study, holds no study or no such run."""
    from selforacle.evaluation.step_keys import FRESH_TRACKS
    from selforacle.evaluation.store import ResultsStore

    runs, caches = [], {}
    for i, folder in enumerate(folders, 1):
        folder = Path(folder)
        if folder.resolve() == Path(own).resolve():
            raise DataError(f"--forecaster-data {folder}: the study's own folder")
        if not (folder / "results.sqlite").is_file():
            raise DataError(f"--forecaster-data {folder}: no study folder (no results.sqlite)")
        label = f"{i}-{folder.resolve().name}"
        with ResultsStore(folder / "results.sqlite", read_only=True) as store:
            fresh = set((store.step_info(FRESH_TRACKS) or {}).get("tracks", ()))
            theirs = study_runs(store, folder)
        mine = [replace(r, name=f"{label}/{r.name}") for r in theirs if r.model in models and r.track not in fresh]
        if not mine:
            raise DataError(f"--forecaster-data {folder}: no training-track runs of {', '.join(models)}")
        runs += mine
        caches[label] = folder / FEATURES_DIR
    return runs, caches


def forget_driven(study: StudyContext, runs: Sequence[str]) -> None:
    """Forget the forecaster's closed-loop runs of `runs` (driven by a forecaster since trained again)."""
    names = set(runs)
    for key in study.store.steps().get("key", ()):
        parts = key.split("/")
        if len(parts) == 5 and parts[0] == "closed-loop" and parts[2] == KIND and parts[4] in names:
            study.store.forget(key)


def _same(a: Any, b: Any) -> bool:
    return (tuple(a) == tuple(b)) if isinstance(a, list | tuple) and isinstance(b, list | tuple) else a == b


def study_forecaster(study: StudyContext, ids: dict[str, int]) -> Any:
    """Leave-one-track-out forecasters of every driving model of a study, fitted (or reused) and their scores of
    the held-out runs stored as FORECASTER, each fold's on the common scale of `whitebox.ByDrivingModel` (0 = its
    median nominal value, 1 = its own 5% threshold), thresholded conformally over the pooled nominal values. A
    file trained with other parameters (`DEFINING`) than `study_params` is trained again and its runs scored again.
    Writes monitors/forecaster-provenance.json. Returns the kind (a `ByDrivingModel` over the folds)."""
    from selforacle.fileio import atomic_write_json
    from selforacle.monitors import load_monitor

    cfg = study.cfg
    runs = [r for r in study_runs(study.store, study.out) if r.name in ids]
    extra, shared = other_study_runs(cfg.forecaster_data, cfg.models, study.out)
    folds_ = folds(runs, "track", cfg.models, fresh=cfg.test_tracks, extra=extra)
    scheme = ("leave one track out" if len(track_groups(cfg.tracks)) == len(set(cfg.tracks))
              else f"{MAX_FOLDS} folds over tracks")
    atomic_write_json(study.monitor_file(KIND).with_name(f"{KIND}-provenance.json"),
                      {"scheme": f"{scheme}, per driving model"
                                 + ("; the fresh roads scored by a forecaster of every training track"
                                    if cfg.test_tracks else ""),
                       "fresh_tracks": list(cfg.test_tracks), "other_studies": [str(f) for f in cfg.forecaster_data],
                       "folds": provenance(folds_)})
    data = StudyData(study.store, [*runs, *extra], cache=Path(study.out) / FEATURES_DIR,
                     route="route" in STUDY_SOURCES, shared=shared)
    members = {}
    for fold in folds_:
        path = study.monitor_file(fold.name)
        forecaster = Forecaster(**study_params(cfg, fold.model))
        if not is_current(study, fold.name, forecaster, [*fold.train, *fold.nominal]):
            if study.is_trained(fold.name):
                study.log(f"training {fold.name} again: its file's parameters or training runs differ from the "
                          "study's")
                for name in fold.test:
                    study.store.forget(score_key("FORECASTER", name))
                forget_driven(study, fold.test)
            study.log(f"training {fold.name} on {len(fold.train)} runs (threshold: {len(fold.nominal)} nominal)")
            started = time.perf_counter()
            forecaster.fit_runs([data[n] for n in fold.train], [data[n] for n in fold.nominal])
            forecaster.save(path)
            with study.store.transaction():
                study.store.add_seconds(cost_key("train", "FORECASTER"), time.perf_counter() - started)
                study.store.put_monitor(fold.name.upper(), KIND, file=str(path), params=forecaster.get_params(),
                                        gamma=forecaster.gamma_.to_dict(), filter_k=forecaster.filter_k_)
                study.store.mark_done(monitor_key(fold.name), name=fold.name.upper(),
                                      runs=sorted([*fold.train, *fold.nominal]))
        members[fold.name] = load_monitor(path)
    kind = ByHeldOutTrack(KIND, members)
    for fold in folds_:
        member = members[fold.name]
        for name in fold.test:
            if study.store.is_done(score_key("FORECASTER", name)):
                continue
            started = time.perf_counter()
            loss = kind.normalise(fold.name, member.score_run(data[name]))
            frames = study.store.frames(ids[name])["frame"].to_numpy()
            if len(frames) != len(loss):
                raise DataError(f"{name}: {len(loss)} forecasts for {len(frames)} stored frames")
            with study.store.transaction():
                study.store.add_seconds(cost_key("score", "FORECASTER"), time.perf_counter() - started)
                study.store.put_distances(ids[name], "FORECASTER", frames, loss)
                study.store.mark_done(score_key("FORECASTER", name))
    if cfg.test_tracks:
        from selforacle.study.learning_curve import learning_curve

        learning_curve(study, runs, data, ids, lambda model: study_params(cfg, model))
    return kind


class ByHeldOutTrack(ByDrivingModel):
    """The study's forecaster kind: one member per driving model and held-out track (`fold_name`), its values on
    the common scale of `ByDrivingModel`; a run is watched, offline and online, by the member that never saw its
    track (`for_run`)."""

    def for_run(self, model: str, track: str | None = None, direction: str = "normal") -> Any:
        """The member that left `track` out (for a fresh road, the one of every training track), on the common
        scale; one that reads the route drives the run's route from its start."""
        if track is None:
            raise DataError(f"{self.kind} watches a run with the member that left its track out: give the track")
        prefix = fold_name(model, "")
        held_out = [n for n in self.members if n.startswith(prefix) and track_token(track) in n[len(prefix):].split("+")]
        name = held_out[0] if held_out else fold_name(model, FRESH)
        self.member(name).for_run(model, track, direction)  # a forecaster with the route map drives this route
        return self.for_model(name)


def load_study_forecaster(study: StudyContext) -> ByHeldOutTrack | None:
    """The study's trained leave-one-track-out forecasters, loaded from their files (what a closed-loop worker
    watches with), or None when the study has none."""
    from selforacle.monitors import load_monitor

    labels = [held_out_label(g) for g in track_groups(study.cfg.tracks)] + ([FRESH] if study.cfg.test_tracks else [])
    names = [fold_name(m, label) for m in study.cfg.models for label in labels]
    members = {n: load_monitor(study.monitor_file(n)) for n in names if study.is_trained(n)}
    return ByHeldOutTrack(KIND, members) if members else None
