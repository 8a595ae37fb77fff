"""Reading the closed-loop results back from the results store (the step `selforacle.study.closed_loop` writes them)
and summing them up per healing action, monitor and epsilon for the report.

Kept below the study so that the report can read them without importing the study.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

#: Prefix of the closed-loop steps in the results store.
STEP = "closed-loop"

#: What the closed loop stores of each driven run's log for `selforacle.evaluation.estimate_split`: the frame of its
#: first alarm episode, its misbehaviours before it, and those after it while slowing, handed over or driving
#: (None in runs stored before they were kept).
DRIVEN_COUNTS = ("first_episode", "driven_before", "driven_after_slowing", "driven_after_handed_over",
                 "driven_after_driving")
RESULT_COLUMNS = ("action", "monitor", "kind", "epsilon", "model", "track", "condition", "direction", "frames",
                  "misbehaviours", "open_misbehaviours", "healing_frames", "episodes", "minutes", "distance_m",
                  "open_frames", "open_distance_m", "fps", "fallback_frames", "wall_seconds", "lead_s",
                  *DRIVEN_COUNTS)


def results(store: Any, actions: Sequence[str] | None = None) -> pd.DataFrame:
    """One row per stored closed-loop run (`RESULT_COLUMNS`), in the order they finished."""
    rows = []
    steps = store.steps()
    for key, info in zip(steps.get("key", ()), steps.get("info", ()), strict=True):
        if not key.startswith(f"{STEP}/") or (actions is not None and info.get("action") not in actions):
            continue
        fps = float(info.get("fps") or 12.0)
        rows.append({**{c: info.get(c) for c in RESULT_COLUMNS},
                     "fallback_frames": int(info.get("fallback_frames") or 0),
                     "wall_seconds": float(info.get("wall_seconds") or math.nan), "lead_s": info.get("lead_s") or [],
                     "misbehaviours": int(info["obes"]) + int(info["crashes"]),
                     "minutes": int(info["frames"]) / fps / 60.0})
    return pd.DataFrame(rows, columns=list(RESULT_COLUMNS))


def _share(num: float, den: float) -> float:
    return num / den if den else math.nan


def summarise(rows: pd.DataFrame) -> dict[str, float]:
    """Totals of some closed-loop runs: misbehaviours, share prevented, healing share, distance per minute, false
    healing per 10 minutes of the nominal ones among them; with 'handover', the share of the unexpected-condition
    frames the fallback drove (`handover_share`) and the median lead time [s] from a handover to the open-loop
    misbehaviour it drove through; the runs and their wall time [s]."""
    unexpected, nominal = rows[rows["condition"] != "nominal"], rows[rows["condition"] == "nominal"]
    open_mis, healed = float(unexpected["open_misbehaviours"].sum()), float(unexpected["misbehaviours"].sum())
    open_minutes = float((rows["open_frames"] / rows["fps"]).sum() / 60.0)
    fallback = unexpected.get("fallback_frames", pd.Series(dtype=float))
    leads = [v for cell in unexpected.get("lead_s", ()) for v in (cell or ())]
    return {
        "handover_share": _share(float(fallback.fillna(0).sum()), float(unexpected["frames"].sum())),
        "median_lead_s": float(np.median(leads)) if leads else math.nan,
        "runs": float(len(rows)), "wall_seconds": float(rows.get("wall_seconds", pd.Series(dtype=float)).sum()),
        "open_misbehaviours": open_mis, "misbehaviours": healed, "prevented": _share(open_mis - healed, open_mis),
        "healing_share": _share(float(rows["healing_frames"].sum()), float(rows["frames"].sum())),
        "distance_per_min": _share(float(rows["distance_m"].sum()), float(rows["minutes"].sum())),
        "open_distance_per_min": _share(float(rows["open_distance_m"].sum()), open_minutes),
        "false_per_10min": _share(10.0 * float(nominal["episodes"].sum()), float(nominal["minutes"].sum())),
        "nominal_minutes": float(nominal["minutes"].sum()),
    }


def closed_loop_tables(df: pd.DataFrame) -> list[dict[str, Any]]:
    """The report's closed-loop tables: per healing action, monitor and epsilon, a `summarise` row per driving
    model, track and condition and one over all its runs (`total`); empty without closed-loop runs."""
    tables = []
    if df.empty:
        return tables
    for (action, monitor, eps), part in df.groupby(["action", "monitor", "epsilon"], sort=False):
        rows = [{"model": model, "track": track, "condition": condition, **summarise(cell)}
                for (model, track, condition), cell in part.groupby(["model", "track", "condition"], sort=False)]
        tables.append({"action": action, "monitor": monitor, "epsilon": float(eps), "rows": rows,
                       "total": summarise(part)})
    return tables

