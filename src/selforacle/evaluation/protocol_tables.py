"""The report's view of the three protocols (issue 11): Table 1 under each with bootstrap intervals, RQ2 under
each, and the numbers that explain why they differ. `report.py` assembles them into report.md.
"""

from __future__ import annotations

import math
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
#: How the report names each protocol.
TITLES = {"strict": "strict (all windows, scikit-learn)", "paper": "paper (the 2020 scripts' sweep)",
          "nominal": "nominal (negatives from nominal runs)"}


def fmt(value: Any) -> str:
    """A table cell: n.a. for null/NaN, 3 decimals for floats, thousands separators for counts."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n.a."
    if isinstance(value, float | np.floating):
        return f"{value:.3f}"
    return f"{int(value):,}"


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


def with_ci(row: Mapping[str, Any], protocol: str, key: str) -> str:
    """'0.312 [0.25, 0.37]' (the AUC and its 95% bootstrap interval) or n.a."""
    value, lo, hi = (row.get(f"{protocol}/{key}{s}") for s in ("", "_lo", "_hi"))
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "n.a."
    return f"{value:.3f}" + (f" [{lo:.2f}, {hi:.2f}]" if lo is not None and not math.isnan(lo) else "")


def protocol_table_markdown(rows: list[dict[str, Any]], protocol: str, epsilons: tuple[float, ...]) -> str:
    """Table 1 under one protocol: per scope and monitor, the AUCs with intervals and the counts per epsilon."""
    head = ["monitor", "AUC-PRC [95% CI]", "AUC-ROC [95% CI]"]
    for eps in epsilons:
        head += [f"{k.upper() if len(k) <= 3 else k.capitalize()} ({eps})" for k in PROTOCOL_COUNTS]
        if protocol == "strict":
            head.append(f"nominal FPR ({eps})")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    scope = None
    for row in rows:
        if row["scope"] != scope:
            scope = row["scope"]
            lines.append(f"| **{scope}** |" + " |" * (len(head) - 1))
        cells = [row["monitor"], with_ci(row, protocol, "auc_prc"), with_ci(row, protocol, "auc_roc")]
        for eps in epsilons:
            cells += [fmt(row.get(f"{protocol}/{k}@{eps}")) for k in PROTOCOL_COUNTS]
            if protocol == "strict":
                cells.append(fmt(row.get(f"nominal_fpr@{eps}")))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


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


def why_they_differ(rows: list[dict[str, Any]], left_out: Mapping[str, float | None]) -> list[str]:
    """The paragraph that explains the gap between the strict and the paper AUCs, with this study's numbers."""
    total = [r for r in rows if r["scope"] == "total" and r.get("paper/auc_roc") is not None]
    if not total:
        return []
    pairs = "; ".join(f"{r['monitor']} {fmt(r.get('strict/auc_roc'))} strict vs {fmt(r.get('paper/auc_roc'))} "
                      f"paper" for r in total)
    shares = "; ".join(f"{name} {share:.0%}" for name, share in left_out.items() if share is not None)
    return ["## Why the protocols differ", "",
            "On this simulator each unexpected condition builds up in 60-s phases, and the autoencoders' errors "
            "follow the condition's intensity (see the timelines): late in a phase, long streaks of consecutive "
            "normal windows score as high as the anomalous windows, so strictly they are false positives at every "
            "threshold that catches the anomalies, and the strict AUCs are low. The 2020 scripts apply the "
            "'consecutive false positives count once' rule at every threshold of their sweep: a normal window after "
            "an alarming normal window is counted neither FP nor TN, so at low thresholds most of a streak leaves "
            "both the numerator and the denominator of the FPR, which stays low, and the ROC and PR areas grow. "
            f"At the median window score as threshold, the paper rule leaves out {shares or 'n.a.'} of the normal "
            f"windows. AUC-ROC (total): {pairs}. The nominal protocol takes its negatives from the nominal runs, "
            "where the error stays low, and so measures separation from nominal driving rather than from the "
            "normal windows of a degraded run.", ""]
