"""The three protocols (docs/evaluation.md) as the report needs them: Table 1 cells under each with bootstrap intervals, RQ2
under each, and the numbers that explain why they differ (rendered by `selforacle.report`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd

from selforacle.alarms import alarms
from selforacle.evaluation.bootstrap import bootstrap_ci
from selforacle.evaluation.labelling import ANOMALOUS, NORMAL
from selforacle.evaluation.protocols import (
    NOMINAL_PREFIX,
    PROTOCOLS,
    paper_previous_scores,
    protocol_auc_arrays,
    protocol_metrics,
    protocol_previous,
    protocol_table,
)

#: Counts and rates of each protocol's Table 1, per epsilon.
PROTOCOL_COUNTS = ("tp", "fp", "tn", "fn", "tpr", "fpr", "precision", "f1", "f3")


def tables_of(unexpected: pd.DataFrame | None, nominal: pd.DataFrame | None) -> dict[str, pd.DataFrame]:
    """Each available protocol's window table (nominal needs both; strict and paper the unexpected runs)."""
    if unexpected is None or not len(unexpected):
        return {}
    return {p: protocol_table(p, unexpected, nominal) for p in PROTOCOLS
            if p != "nominal" or (nominal is not None and len(nominal))}


def auc_intervals(protocol: str, table: pd.DataFrame, *, seed: int = 0) -> dict[str, tuple[float, float] | None]:
    """95% bootstrap intervals of a protocol's AUC-ROC and AUC-PRC, resampling runs (unexpected-condition and
    nominal runs separately for the nominal protocol)."""
    score = table["score"].to_numpy(dtype=np.float64)
    anomalous = (table["kind"] == ANOMALOUS).to_numpy()
    prev = protocol_previous(protocol, table) if protocol == "paper" else np.full(len(table), np.nan)
    runs = table["run"].astype(str)
    strata = runs.str.startswith(NOMINAL_PREFIX).to_numpy() if protocol == "nominal" else None
    roc, prc = bootstrap_ci(runs.to_numpy(), lambda i: protocol_auc_arrays(protocol, score[i], anomalous[i], prev[i]),
                            strata=strata, seed=seed)
    return {"auc_roc": roc, "auc_prc": prc}


def protocol_cells(
    unexpected: pd.DataFrame | None, nominal: pd.DataFrame | None, thetas: Mapping[float, float], *, seed: int = 0
) -> dict[str, Any]:
    """Flat Table 1 cells of every protocol: '<protocol>/auc_prc', '.../auc_prc_lo', '.../auc_prc_hi' (and ROC),
    '<protocol>/<count>@<epsilon>' for `PROTOCOL_COUNTS`; absent where a protocol is unavailable."""
    cells: dict[str, Any] = {}
    for p, table in tables_of(unexpected, nominal).items():
        for i, (eps, theta) in enumerate(thetas.items()):
            m = protocol_metrics(p, table, theta)
            if i == 0:
                cells[f"{p}/auc_prc"], cells[f"{p}/auc_roc"] = m["auc_prc"], m["auc_roc"]
            cells.update({f"{p}/{k}@{eps}": m[k] for k in PROTOCOL_COUNTS})
        for key, ci in auc_intervals(p, table, seed=seed).items():
            cells[f"{p}/{key}_lo"], cells[f"{p}/{key}_hi"] = ci if ci is not None else (None, None)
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


