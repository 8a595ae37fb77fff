"""The three protocols (docs/evaluation.md) as the report needs them: Table 1 cells under each with bootstrap intervals
(resampling runs, and tracks for the road-level ones), RQ2 under each, and the numbers that explain why they differ
(rendered by `selforacle.report`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd

from selforacle.alarms import alarms
from selforacle.evaluation.bootstrap import Statistic, bootstrap_ci, cluster_bootstrap_ci
from selforacle.evaluation.protocols import (
    NOMINAL_PREFIX,
    PROTOCOLS,
    paper_previous_scores,
    protocol_metrics,
    protocol_previous,
    protocol_table,
)
from selforacle.evaluation.resampled_aucs import ResampledAUCs
from selforacle.labels import ANOMALOUS, NORMAL

#: Counts and rates of each protocol's Table 1, per epsilon.
PROTOCOL_COUNTS = ("tp", "fp", "tn", "fn", "tpr", "fpr", "precision", "f1", "f3")


def tables_of(unexpected: pd.DataFrame | None, nominal: pd.DataFrame | None) -> dict[str, pd.DataFrame]:
    """Each available protocol's window table (nominal needs both; strict and paper the unexpected runs)."""
    if unexpected is None or not len(unexpected):
        return {}
    return {p: protocol_table(p, unexpected, nominal) for p in PROTOCOLS
            if p != "nominal" or (nominal is not None and len(nominal))}


def _auc_statistic(protocol: str, table: pd.DataFrame) -> Statistic:
    """(AUC-ROC, AUC-PRC) of the windows at the given indices of a protocol's table: what both bootstraps compute."""
    score = table["score"].to_numpy(dtype=np.float64)
    anomalous = (table["kind"] == ANOMALOUS).to_numpy()
    prev = protocol_previous(protocol, table) if protocol == "paper" else np.full(len(table), np.nan)
    return ResampledAUCs(protocol, score, anomalous, prev)


def auc_intervals(protocol: str, table: pd.DataFrame, *, seed: int = 0) -> dict[str, tuple[float, float] | None]:
    """95% bootstrap intervals of a protocol's AUC-ROC and AUC-PRC, resampling runs (unexpected-condition and
    nominal runs separately for the nominal protocol)."""
    runs = table["run"].astype(str)
    strata = runs.str.startswith(NOMINAL_PREFIX).to_numpy() if protocol == "nominal" else None
    roc, prc = bootstrap_ci(runs.to_numpy(), _auc_statistic(protocol, table), strata=strata, seed=seed)
    return {"auc_roc": roc, "auc_prc": prc}


def run_tracks(*scores: pd.DataFrame) -> dict[str, str]:
    """The track of each run of scores tables with run and track columns (the track from the run's setting)."""
    pairs = [df[["run", "track"]].drop_duplicates() for df in scores]
    return {str(r): str(t) for df in pairs for r, t in zip(df["run"], df["track"], strict=True)}


def window_tracks(table: pd.DataFrame, tracks: Mapping[str, str]) -> np.ndarray:
    """The track of each window of a protocol's table (a nominal-protocol run is looked up without its
    `NOMINAL_PREFIX`); ValueError naming a run whose track is unknown."""
    of_run = {}
    for run in table["run"].astype(str).unique():
        bare = run if run in tracks else run.removeprefix(NOMINAL_PREFIX)
        if bare not in tracks:
            raise ValueError(f"no track known for run {run!r}")
        of_run[run] = tracks[bare]
    return table["run"].astype(str).map(of_run).to_numpy(dtype=object)


def road_auc_intervals(protocol: str, table: pd.DataFrame, tracks: Mapping[str, str], *,
                       seed: int = 0) -> dict[str, tuple[float, float] | None]:
    """95% road-level intervals of a protocol's AUC-ROC and AUC-PRC, resampling tracks with all their runs
    (`cluster_bootstrap_ci`); None with fewer than two tracks."""
    roc, prc = cluster_bootstrap_ci(window_tracks(table, tracks), _auc_statistic(protocol, table), seed=seed) \
        if len(table) else (None, None)
    return {"auc_roc": roc, "auc_prc": prc}


def protocol_cells(
    unexpected: pd.DataFrame | None, nominal: pd.DataFrame | None, thetas: Mapping[float, float], *, seed: int = 0,
    tracks: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """Flat Table 1 cells of every protocol: '<protocol>/auc_prc', '.../auc_prc_lo', '.../auc_prc_hi' (and ROC),
    '<protocol>/<count>@<epsilon>' for `PROTOCOL_COUNTS`; absent where a protocol is unavailable. With `tracks`
    (run -> track) also the road-level interval '.../auc_prc_road_lo', '.../auc_prc_road_hi' (and ROC) and
    '<protocol>/roads', the distinct tracks of its windows (None without `tracks`)."""
    cells: dict[str, Any] = {}
    for p, table in tables_of(unexpected, nominal).items():
        for i, (eps, theta) in enumerate(thetas.items()):
            m = protocol_metrics(p, table, theta)
            if i == 0:
                cells[f"{p}/auc_prc"], cells[f"{p}/auc_roc"] = m["auc_prc"], m["auc_roc"]
            cells.update({f"{p}/{k}@{eps}": m[k] for k in PROTOCOL_COUNTS})
        for key, ci in auc_intervals(p, table, seed=seed).items():
            cells[f"{p}/{key}_lo"], cells[f"{p}/{key}_hi"] = ci if ci is not None else (None, None)
        road = road_auc_intervals(p, table, tracks, seed=seed) if tracks is not None else {}
        cells[f"{p}/roads"] = len(set(window_tracks(table, tracks))) if tracks is not None else None
        for key in ("auc_roc", "auc_prc"):
            ci = road.get(key)
            cells[f"{p}/{key}_road_lo"], cells[f"{p}/{key}_road_hi"] = ci if ci is not None else (None, None)
    return cells


def rq2_rows(
    monitor: str, unexpected: list[tuple[int, pd.DataFrame]], nominal: Mapping[int, pd.DataFrame], theta: float,
    fps: float,
) -> list[dict[str, Any]]:
    """RQ2 rows of one monitor: per reaction (frames) and protocol, AUC-PRC, AUC-ROC and TPR at theta."""
    rows = []
    for reaction, windows in unexpected:
        for p, table in tables_of(windows, nominal.get(reaction)).items():
            m = protocol_metrics(p, table, theta)
            rows.append({"monitor": monitor, "protocol": p, "reaction_frames": reaction,
                         "reaction_s": reaction / fps, "auc_prc": m["auc_prc"], "auc_roc": m["auc_roc"],
                         "tpr": m["tpr"]})
    return rows


def paper_left_out_share(windows: pd.DataFrame) -> float | None:
    """Share of the normal windows that the paper rule counts neither FP nor TN at the median window score."""
    normal = (windows["kind"] == NORMAL).to_numpy()
    if not normal.any():
        return None
    score = windows["score"].to_numpy(dtype=np.float64)
    theta = float(np.sort(score)[len(score) // 2])
    prev = paper_previous_scores(windows)
    return float(np.count_nonzero(normal & alarms(score, theta) & alarms(prev, theta)) / normal.sum())


