"""The supervised `forecaster` monitor kind, in one package; this module is its interface.

* `model`: the monitor (`Forecaster`), its online stream and the runs it learns from (`RunData`, `load_run`);
* `features`: what it sees of a frame and how a run's recent history becomes features;
* `trees`: the boosted trees as plain arrays, so a forecaster file loads without running code;
* `route`: the route map (`Route`, `Odometer`): the road's curvature ahead of the car;
* `crossfit`: the folds that keep every scored run out of the forecaster that scores it, and the cross-fit.

Code outside the package imports from here, never from the modules (tests/test_architecture.py checks it).
Training, storing and scoring a study's folds, which needs the study, is `selforacle.study.forecasting`.
"""

from __future__ import annotations

from selforacle.monitors.forecaster.crossfit import (
    FRESH,
    KIND,
    MAX_FOLDS,
    SCHEMES,
    CrossFit,
    Fold,
    StudyData,
    StudyRun,
    check_fold,
    cross_fit,
    fold_name,
    folds,
    held_out_label,
    provenance,
    study_runs,
    track_groups,
    track_token,
)
from selforacle.monitors.forecaster.features import (
    IMAGE_NAMES,
    PRIVILEGED,
    ROUTE_AHEAD_M,
    ROUTE_NAMES,
    SOURCES,
    TELEMETRY_NAMES,
    History,
    TelemetryState,
    base_names,
    check_inputs,
    feature_names,
    image_stats,
    telemetry_rows,
)
from selforacle.monitors.forecaster.model import (
    DEFAULT_LEARNER,
    LEARNERS,
    NOMINAL,
    ROUTE_LEARNER,
    Forecaster,
    ForecastStream,
    RunData,
    default_learner,
    frame_targets,
    load_run,
    run_meta,
    run_route,
)
from selforacle.monitors.forecaster.route import Odometer, Route, route_rows
from selforacle.monitors.forecaster.trees import TreeArrays

__all__ = [
    "DEFAULT_LEARNER", "FRESH", "IMAGE_NAMES", "KIND", "LEARNERS", "MAX_FOLDS", "NOMINAL", "PRIVILEGED",
    "ROUTE_AHEAD_M", "ROUTE_LEARNER", "ROUTE_NAMES", "SCHEMES", "SOURCES", "TELEMETRY_NAMES", "CrossFit", "Fold",
    "ForecastStream", "Forecaster", "History", "Odometer", "Route", "RunData", "StudyData", "StudyRun",
    "TelemetryState", "TreeArrays",
    "base_names", "check_fold", "check_inputs", "cross_fit", "default_learner", "feature_names", "fold_name", "folds",
    "frame_targets", "held_out_label", "image_stats", "load_run", "provenance", "route_rows", "run_meta", "run_route",
    "study_runs", "telemetry_rows", "track_groups", "track_token",
]
