"""The forecaster's learning curve on the fresh roads: trained on the first 3, 6, ... training tracks (the
study's `--tracks` order), each model's forecaster scores the fresh roads' runs; the evaluation reads the stored
values (`selforacle.evaluation.study_results.learning_curve_rows`).

Each size's forecasts are stored as monitor `FORECASTER@<n>` (the curve's last point, every training track, is
the study's own fresh-road forecaster, `FORECASTER`); the sizes go to the store's step `LEARNING_CURVE_KEY`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

from selforacle.evaluation.step_keys import cost_key, score_key
from selforacle.evaluation.study_results import LEARNING_CURVE_KEY
from selforacle.monitors.forecaster import NOMINAL, Forecaster, StudyData, StudyRun
from selforacle.study.context import StudyContext

#: Training-track counts of the curve (the last point is every training track).
SIZES: tuple[int, ...] = (3, 6)


def curve_sizes(tracks: Sequence[str], sizes: Sequence[int] | None = None) -> list[int]:
    """The counts of training tracks the curve is drawn at: `sizes` (default SIZES) below the number of tracks,
    then all."""
    n = len(tracks)
    return [s for s in sorted(set(SIZES if sizes is None else sizes)) if s < n] + [n]


def score_name(size: int, total: int) -> str:
    """The stored monitor name of the curve's point at `size` of `total` training tracks."""
    return "FORECASTER" if size >= total else f"FORECASTER@{size}"


def learning_curve(study: StudyContext, runs: Sequence[StudyRun], data: StudyData, ids: dict[str, int],
                   params: Any) -> list[int]:
    """Fit (or reuse) each model's forecaster on the first n training tracks for each size below all, score the
    fresh roads' runs with it and store the values; returns the sizes. `params(model)` gives a forecaster's
    parameters (the study's)."""
    from selforacle.study.whitebox import ByDrivingModel

    cfg = study.cfg
    tracks, fresh = list(cfg.tracks), set(cfg.test_tracks)
    sizes = curve_sizes(tracks)
    for size in sizes[:-1]:
        subset, name = set(tracks[:size]), score_name(size, len(tracks))
        for model in cfg.models:
            mine = [r for r in runs if r.model == model]
            test = [r.name for r in mine if r.track in fresh]
            if all(study.store.is_done(score_key(name, n)) for n in test):
                continue
            train = [r.name for r in mine if r.track in subset and r.condition != NOMINAL]
            nominal = [r.name for r in mine if r.track in subset and r.condition == NOMINAL]
            study.log(f"learning curve: forecaster of {model} on {size} training tracks ({len(train)} runs)")
            forecaster = Forecaster(**params(model))
            started = time.perf_counter()
            forecaster.fit_runs([data[n] for n in train], [data[n] for n in nominal])
            study.store.add_seconds(cost_key("train", name), time.perf_counter() - started)
            scale = ByDrivingModel(name, {model: forecaster})  # the common scale, as the study's forecaster's
            for run in test:
                loss = scale.normalise(model, forecaster.score_run(data[run]))
                frames = study.store.frames(ids[run])["frame"].to_numpy()
                with study.store.transaction():
                    study.store.put_distances(ids[run], name, frames, loss)
                    study.store.mark_done(score_key(name, run))
    study.store.mark_done(LEARNING_CURVE_KEY, sizes=sizes, tracks=tracks)
    return sizes
