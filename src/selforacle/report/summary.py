"""The summary that opens the study report: the answer in at most ten lines, from the stored results.

Scope (runs, misbehaviours, frames); per protocol the best monitor's AUC-PRC with its 95% intervals, resampling runs
and resampling roads (tracks), beside the chance level; the best monitor per condition, one line per group of
conditions; the closed-loop headline when the study drove with healing, and the best driven handover point against
the closed-loop target; where the study's time went. Nothing is
recomputed: chance is the anomalous share of the windows the stored counts hold.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import pandas as pd

from selforacle.report.closed_loop import driven_handover, headline, target_sentence
from selforacle.report.tables import ONE_ROAD, TITLES, missing, road_ci, study_step_seconds, with_ci
from selforacle.sim.conditions import CONDITIONS

#: The most lines the summary has.
MAX_LINES = 10
#: Groups of unexpected conditions, each one summary line; a condition in no group is listed under `OTHER`.
CONDITION_GROUPS: dict[str, tuple[str, ...]] = {"weather and light": tuple(c for c in CONDITIONS if c != "nominal")}
OTHER = "other conditions"


def condition_groups(conditions: Sequence[str]) -> dict[str, list[str]]:
    """The study's unexpected conditions by group, in the groups' order (unknown conditions last, under OTHER)."""
    out: dict[str, list[str]] = {}
    for c in conditions:
        if c == "nominal":
            continue
        group = next((g for g, members in CONDITION_GROUPS.items() if c in members), OTHER)
        out.setdefault(group, []).append(c)
    order = [*CONDITION_GROUPS, OTHER]
    return {g: out[g] for g in order if g in out}


def scope_line(grid: Sequence[Mapping[str, Any]], monitors: int) -> str:
    """Runs (nominal and unexpected), misbehaviours (OBEs and crashes), frames and monitors."""
    table = pd.DataFrame(grid)
    if table.empty:
        return f"**Scope.** No finished runs; {monitors} monitor(s)."
    nominal = int((table["condition"] == "nominal").sum())
    return (f"**Scope.** {len(table)} runs ({len(table) - nominal} under unexpected conditions, {nominal} nominal), "
            f"{int(table['misbehaviours'].sum())} misbehaviours ({int(table['obes'].sum())} OBEs, "
            f"{int(table['crashes'].sum())} crashes), {int(table['frames'].sum()):,} frames; {monitors} monitors.")


def chance(row: Mapping[str, Any], protocol: str, epsilon: float = 0.05) -> float | None:
    """The AUC-PRC of chance under a protocol: the anomalous share of the windows its stored counts hold."""
    counts = [row.get(f"{protocol}/{k}@{epsilon}") for k in ("tp", "fn", "fp", "tn")]
    if any(missing(c) for c in counts) or not sum(counts):
        return None
    return float(counts[0] + counts[1]) / float(sum(counts))


def best(rows: Sequence[Mapping[str, Any]], key: str) -> Mapping[str, Any] | None:
    """The row with the highest finite `key`, or None."""
    scored = [r for r in rows if not missing(r.get(key)) and math.isfinite(float(r[key]))]
    return max(scored, key=lambda r: float(r[key])) if scored else None


def protocol_lines(rows: Sequence[Mapping[str, Any]], protocols: Sequence[str]) -> list[str]:
    """Per protocol: the best monitor over all driving models by AUC-PRC, its run- and road-level intervals and
    chance."""
    total = [r for r in rows if r.get("scope") == "total"]
    lines = []
    for p in protocols:
        top = best(total, f"{p}/auc_prc")
        if top is None:
            continue
        level = chance(top, p)
        lines.append(f"**Best, {TITLES[p]}:** {top['monitor']}, AUC-PRC {intervals(top, p, 'auc_prc')}; AUC-ROC "
                     f"{intervals(top, p, 'auc_roc')}; chance AUC-PRC "
                     + ("n.a." if level is None else f"{level:.3f}") + ".")
    return lines


def intervals(row: Mapping[str, Any], protocol: str, key: str) -> str:
    """An AUC with its 95% interval resampling runs, then its road-level one (resampling tracks with all their
    runs), the one that speaks for a road the study did not drive."""
    value, road = with_ci(row, protocol, key), road_ci(row, protocol, key)
    runs = f"{value} resampling runs" if "[" in value else value
    if road == ONE_ROAD:
        return f"{runs}, no road-level interval (one road)"
    return f"{runs}, " + ("road-level n.a." if road == "n.a." else f"{road} resampling roads")


def condition_lines(per_condition: Sequence[Mapping[str, Any]]) -> list[str]:
    """One line per group of conditions: the best monitor of each condition by strict AUC-PRC, with chance."""
    table = pd.DataFrame(per_condition)
    if table.empty:
        return []
    lines = []
    for group, conditions in condition_groups(list(dict.fromkeys(table["condition"]))).items():
        cells = []
        for c in conditions:
            top = best(table[table["condition"] == c].to_dict("records"), "auc_prc")
            if top is not None:
                level = top.get("chance_auc_prc")
                cells.append(f"{c} {top['monitor']} {float(top['auc_prc']):.3f}"
                             + ("" if missing(level) else f" (chance {float(level):.3f})"))
        if cells:
            lines.append(f"**Best per condition, {group} (strict AUC-PRC):** " + "; ".join(cells) + ".")
    return lines


def time_line(steps: pd.DataFrame) -> str | None:
    """The study's wall time and each step's share of it, largest first."""
    times = {k: v for k, v in study_step_seconds(steps)[0].items() if v > 0}
    total = sum(times.values())
    if not total:
        return None
    parts = ", ".join(f"{k} {v / total:.0%}" for k, v in sorted(times.items(), key=lambda kv: -kv[1]))
    return f"**Time.** {_duration(total)} of wall time: {parts}."


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def summary_lines(results: Mapping[str, Any], steps: pd.DataFrame, protocols: Sequence[str]) -> list[str]:
    """The report's opening summary as Markdown list items (at most `MAX_LINES`)."""
    lines = [scope_line(results.get("grid", []), len(results.get("monitors", [])))]
    lines += protocol_lines(results.get("rows", []), protocols)
    lines += condition_lines(results.get("per_condition", []))
    closed = headline(results.get("closed_loop") or [])
    if closed:
        lines.append(f"**Closed loop.** {closed}")
    target = target_sentence(driven_handover(results.get("closed_loop") or []))
    if target:
        lines.append(f"**Closed-loop target.** {target}")
    spent = time_line(steps)
    if spent:
        lines.append(spent)
    return [f"- {line}" for line in lines[:MAX_LINES]]
