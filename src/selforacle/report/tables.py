"""Markdown tables of the study report, from stored results: cells, Table 1 under a protocol, the grid of
misbehaviours, the datasheet, the cost per monitor, the monitors, the RQ1 breakdowns."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from selforacle.evaluation.step_keys import COST, PART_OF, TIME
from selforacle.sim.conditions import ALL_CONDITIONS, STRESSOR_GROUP

#: Counts and rates of each protocol's Table 1, per epsilon (as `selforacle.evaluation.protocol_tables` stores).
PROTOCOL_COUNTS = ("tp", "fp", "tn", "fn", "tpr", "fpr", "precision", "f1", "f3")
#: Columns of the grid table (`selforacle.study.grid.collect_table`), as the results store them.
GRID_COLUMNS = ("model", "track", "condition", "direction", "laps", "frames", "seconds", "obes", "crashes",
                "misbehaviours", "recording")
#: How the report names each protocol.
TITLES = {"strict": "strict (all windows, scikit-learn)", "paper": "paper (the 2020 scripts' sweep)",
          "nominal": "nominal (negatives from nominal runs)"}


def missing(value: Any) -> bool:
    return value is None or (isinstance(value, float | np.floating) and math.isnan(value))


def fmt(value: Any) -> str:
    """A table cell: n.a. for null/NaN, 3 decimals for floats, thousands separators for counts."""
    if missing(value):
        return "n.a."
    if isinstance(value, float | np.floating):
        return f"{value:.3f}"
    return f"{int(value):,}"


def pct(value: float | None) -> str:
    """A share as a whole percentage ('48%'), n.a. for None or a non-finite value."""
    return "n.a." if value is None or not math.isfinite(value) else f"{value:.0%}"


def num(value: float | None, digits: int = 1) -> str:
    """A number with `digits` decimals, n.a. for None or a non-finite value."""
    return "n.a." if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def with_ci(row: Mapping[str, Any], protocol: str, key: str) -> str:
    """'0.312 [0.25, 0.37]' (the AUC and its run-level 95% bootstrap interval) or n.a."""
    value, lo, hi = (row.get(f"{protocol}/{key}{s}") for s in ("", "_lo", "_hi"))
    if missing(value):
        return "n.a."
    return f"{value:.3f}" + (f" [{lo:.2f}, {hi:.2f}]" if not missing(lo) and not missing(hi) else "")


#: The road-level interval where the study drove one track: resampling roads needs two.
ONE_ROAD = "n.a. (one road)"


def road_ci(row: Mapping[str, Any], protocol: str, key: str) -> str:
    """'[0.21, 0.44]' (the road-level 95% interval: tracks resampled with all their runs), `ONE_ROAD` with a
    single track, or n.a."""
    lo, hi = (row.get(f"{protocol}/{key}_road{s}") for s in ("_lo", "_hi"))
    if not missing(lo) and not missing(hi):
        return f"[{lo:.2f}, {hi:.2f}]"
    roads = row.get(f"{protocol}/roads")
    return ONE_ROAD if not missing(roads) and int(roads) < 2 else "n.a."


def markdown_rows(head: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """A Markdown table: header, separator, one line per row."""
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(r) + " |" for r in rows]


#: The compact Table 1 at this epsilon: AUCs with intervals, then these rates.
COMPACT_EPSILON = 0.05
COMPACT_RATES = ("tpr", "fpr", "f3")


def _head(key: str, eps: float) -> str:
    return f"{key.upper() if len(key) <= 3 else key.capitalize()} ({eps})"


def _scoped(rows: list[dict[str, Any]], head: list[str], cells: Any) -> str:
    """A table with a bold row naming each scope (driving model or total) before its monitors' rows."""
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    scope = None
    for row in rows:
        if row["scope"] != scope:
            scope = row["scope"]
            lines.append(f"| **{scope}** |" + " |" * (len(head) - 1))
        lines.append("| " + " | ".join([row["monitor"], *cells(row)]) + " |")
    return "\n".join(lines)


#: The compact Table 1's column of road-level intervals, beside the run-level ones.
ROAD_HEAD = "road-level 95% CI (AUC-PRC; AUC-ROC)"


def road_cell(row: Mapping[str, Any], protocol: str) -> str:
    """The road-level intervals of both AUCs in one cell: '[0.21, 0.44]; [0.70, 0.91]', or one n.a. for both."""
    prc, roc = road_ci(row, protocol, "auc_prc"), road_ci(row, protocol, "auc_roc")
    return prc if prc == roc and prc.startswith("n.a.") else f"{prc}; {roc}"


def protocol_table_markdown(rows: list[dict[str, Any]], protocol: str, epsilon: float = COMPACT_EPSILON) -> str:
    """Table 1 under one protocol, compact: per scope and monitor, the AUCs with run-level intervals, their
    road-level intervals, and TPR, FPR and F3 at one epsilon (strict also the FPR over the nominal runs)."""
    head = ["monitor", "AUC-PRC [95% CI]", "AUC-ROC [95% CI]", ROAD_HEAD, *(_head(k, epsilon) for k in COMPACT_RATES)]
    if protocol == "strict":
        head.append(f"nominal FPR ({epsilon})")

    def cells(row: dict[str, Any]) -> list[str]:
        out = [with_ci(row, protocol, "auc_prc"), with_ci(row, protocol, "auc_roc"), road_cell(row, protocol)]
        out += [fmt(row.get(f"{protocol}/{k}@{epsilon}")) for k in COMPACT_RATES]
        return out + ([fmt(row.get(f"nominal_fpr@{epsilon}"))] if protocol == "strict" else [])

    return _scoped(rows, head, cells)


def protocol_counts_markdown(rows: list[dict[str, Any]], protocol: str, epsilon: float) -> str:
    """Table 1's counts and rates under one protocol at one epsilon (the collapsible part of the report)."""
    head = ["monitor", *(_head(k, epsilon) for k in PROTOCOL_COUNTS)]
    if protocol == "strict":
        head.append(f"nominal FPR ({epsilon})")

    def cells(row: dict[str, Any]) -> list[str]:
        out = [fmt(row.get(f"{protocol}/{k}@{epsilon}")) for k in PROTOCOL_COUNTS]
        return out + ([fmt(row.get(f"nominal_fpr@{epsilon}"))] if protocol == "strict" else [])

    return _scoped(rows, head, cells)


def grid_markdown(table: pd.DataFrame) -> str:
    """Misbehaviours (OBEs + crashes) as model x track rows and condition columns, plus totals."""
    if table.empty:
        return "No finished runs.\n"
    conditions = [c for c in ALL_CONDITIONS if c in set(table["condition"])]
    conditions += [c for c in dict.fromkeys(table["condition"]) if c not in conditions]
    lines = ["| model | track | direction | " + " | ".join(conditions) + " | total |",
             "|---|---|---|" + "---|" * (len(conditions) + 1)]
    for (model, track, direction), group in table.groupby(["model", "track", "direction"], sort=False):
        cells = []
        for c in conditions:
            row = group[group["condition"] == c]
            cells.append("" if row.empty else f"{int(row['obes'].iloc[0])}/{int(row['crashes'].iloc[0])}")
        total = f"{int(group['obes'].sum())}/{int(group['crashes'].sum())}"
        lines.append(f"| {model} | {track} | {direction} | " + " | ".join(cells) + f" | {total} |")
    lines.append("")
    lines.append(f"Cells are OBEs/crashes; {len(table)} runs, {int(table['misbehaviours'].sum())} misbehaviours "
                 f"in total, {int(table['frames'].sum())} frames.")
    return "\n".join(lines) + "\n"


def datasheet_markdown(grid: pd.DataFrame) -> str:
    """The dataset's datasheet: episodes (OBEs, crashes) and frames per driving model, track and condition."""
    lines = ["# Datasheet: the study's labelled recordings", "",
             "Each simulation is one Udacity-format recording under `grid/recordings/<model>-<track>-<condition>/`"
             " (`driving_log.csv` + `IMG/`), with per-frame `misbehaviour`, `crashed`, `obe`, `cte`, `intensity`"
             " and `daylight` columns (see docs/simulator.md). A misbehaviour episode is a maximal run of"
             " misbehaviour frames; it is a crash when any of its frames has `crashed` set, else an OBE.", "",
             "| model | track | condition | frames | simulated s | OBEs | crashes |", "|---|---|---|---|---|---|---|"]
    for r in grid.itertuples(index=False):
        seconds = "n.a." if missing(r.seconds) else f"{float(r.seconds):.0f}"
        lines.append(f"| {r.model} | {r.track} | {r.condition} | {int(r.frames):,} | {seconds} | "
                     f"{int(r.obes)} | {int(r.crashes)} |")
    if grid.empty:
        return "\n".join(lines + ["", "No finished runs."]) + "\n"
    lines += ["", f"Totals: {len(grid)} recordings, {int(grid['frames'].sum()):,} frames, "
              f"{int(grid['obes'].sum())} OBEs and {int(grid['crashes'].sum())} crashes "
              f"({int(grid['misbehaviours'].sum())} episodes)."]
    by = grid.groupby("condition", sort=False)[["obes", "crashes"]].sum()
    lines += ["", "| condition | OBEs | crashes |", "|---|---|---|"]
    lines += [f"| {c} | {int(v.obes)} | {int(v.crashes)} |" for c, v in by.iterrows()]
    return "\n".join(lines) + "\n"


def step_seconds(steps: pd.DataFrame, prefix: str) -> dict[str, float]:
    """Seconds stored under the steps `<prefix>...`, by the rest of the key."""
    return {k.removeprefix(prefix): float(v.get("seconds") or 0.0)
            for k, v in zip(steps.get("key", ()), steps.get("info", ()), strict=True) if k.startswith(prefix)}


def study_step_seconds(steps: pd.DataFrame) -> tuple[dict[str, float], dict[str, dict[str, float]]]:
    """The seconds of each study step (`time/...`), and of each part timed inside a step, by step: a part's
    seconds are its step's already, so only the steps sum to the study's time."""
    whole, parts = {}, {}
    for name, seconds in step_seconds(steps, TIME).items():
        if name in PART_OF:
            parts.setdefault(PART_OF[name], {})[name] = seconds
        else:
            whole[name] = seconds
    return whole, parts


def cost_lines(steps: pd.DataFrame, total_s: float) -> list[str]:
    """Training and scoring seconds per monitor (the study's `cost/...` steps) and their share of the study."""
    cost: dict[str, dict[str, float]] = {}
    for key, seconds in step_seconds(steps, COST).items():
        what, name = key.split("/", 1)
        cost.setdefault(name, {})[what] = seconds
    if not cost:
        return []
    lines = ["## Cost per monitor", "",
             "Seconds of wall time on this machine, summed over the study's invocations: training (fit and calibration), decoding "
             "the recordings for scoring (split between the monitors sharing a decode) and scoring; share of the "
             "whole study's time.", ""]
    rows = []
    for name, c in cost.items():
        total = c.get("train", 0.0) + c.get("decode", 0.0) + c.get("score", 0.0)
        rows.append([name, f"{c.get('train', 0.0):.0f}", f"{c.get('decode', 0.0):.0f}", f"{c.get('score', 0.0):.0f}",
                     f"{total:.0f}", f"{total / total_s:.1%}" if total_s else "n/a"])
    head = ("monitor", "training s", "decode s", "scoring s", "total s", "share of study")
    return lines + markdown_rows(head, rows) + [""]


def monitors_lines(monitors: Sequence[Mapping[str, Any]]) -> list[str]:
    """The monitors table (name, kind, filter k, thresholds, gamma fit) and the DeepRoad settings line."""
    def made(m: Mapping[str, Any]) -> list[str]:
        p = m.get("provenance") or {}
        return [str(p.get("selforacle_version", "n.a.")), str(p.get("seed", "n.a."))]

    lines = ["## Monitors", "", "Selforacle version and seed: what made each monitor file (`selforacle monitor info` "
             "shows the rest of its provenance).", ""] + markdown_rows(
        ("monitor", "kind", "filter k", "theta 0.05", "theta 0.01", "gamma fit", "made by selforacle", "seed"),
        [[m["name"], m["kind"], str(m["filter_k"]), f"{m['thetas']['0.05']:.5g}", f"{m['thetas']['0.01']:.5g}",
          m.get("gamma", ""), *made(m)] for m in monitors])
    deeproad = [m for m in monitors if m["name"].startswith("DeepRoad")]
    if deeproad:
        params = deeproad[0].get("params", {})
        settings = {k: params[k] for k in ("input_size", "score_stride", "pca_frames") if k in params}
        lines += ["", f"DeepRoad rows: {deeproad[0]['name']}; settings {settings}."]
    return lines


def per_condition_lines(rows: Sequence[Mapping[str, Any]], figure: str | None) -> list[str]:
    """RQ1 per unexpected condition: strict AUC-PRC per monitor (rows) and condition (columns), under the chance
    level and the anomalous windows of each condition (one column per condition keeps the table narrow)."""
    if not rows:
        return []
    table = condition_labels(pd.DataFrame(rows))
    conditions = list(dict.fromkeys(table["condition"]))
    first = table.drop_duplicates("condition").set_index("condition")
    body = [["*chance*", *(fmt(first.loc[c, "chance_auc_prc"]) for c in conditions)],
            ["*anomalous/windows*", *(f"{int(first.loc[c, 'anomalous_windows'])}/{int(first.loc[c, 'windows'])}"
                                      for c in conditions)]]
    for monitor, part in table.groupby("monitor", sort=False):
        by = part.set_index("condition")["auc_prc"]
        body.append([monitor, *(fmt(by.get(c)) if c in by.index else "n.a." for c in conditions)])
    lines = ["## RQ1 per condition: strict AUC-PRC", "",
             "Strict AUC-PRC of each monitor over the windows of each unexpected condition (every driving model and "
             "track; `report/per_condition.csv` also has AUC-ROC and TPR at epsilon 0.05). *chance*: the anomalous "
             "windows' share, the AUC-PRC of a monitor that cannot tell them apart.", ""]
    lines += markdown_rows(["monitor", *conditions], body)
    lines += stressor_sentence(pd.DataFrame(rows))
    return lines + (["", f"![per-condition AUC-PRC]({figure})"] if figure else [])


def condition_labels(table: pd.DataFrame) -> pd.DataFrame:
    """The per-condition table with each stressor's condition labelled '<name> (no visual change)'."""
    if "group" not in table:
        return table
    stressed = table["group"] == STRESSOR_GROUP
    return table.assign(condition=table["condition"].where(~stressed, table["condition"] + f" ({STRESSOR_GROUP})"))


def stressor_sentence(table: pd.DataFrame) -> list[str]:
    """One sentence on the stressor runs: how far the best monitor is above chance where the image stays nominal."""
    if "group" not in table or not (table["group"] == STRESSOR_GROUP).any():
        return []
    part = table[table["group"] == STRESSOR_GROUP].dropna(subset=["auc_prc"])
    if part.empty:
        return ["", "Under the stressors (no visual change) no monitor has a defined AUC-PRC."]
    best = part.loc[part["auc_prc"].astype(float).idxmax()]
    lift = float(best["auc_prc"]) / float(best["chance_auc_prc"]) if best["chance_auc_prc"] else float("nan")
    roc = part.groupby("monitor")["auc_roc"].mean()
    return ["", f"Under the stressors, whose images stay nominal, the best strict AUC-PRC is {fmt(best['auc_prc'])} "
                f"({best['monitor']} under {best['condition']}, {lift:.1f}x its chance of "
                f"{fmt(best['chance_auc_prc'])}); the monitors' mean AUC-ROC there ranges from {fmt(roc.min())} "
                f"to {fmt(roc.max())}, where 0.5 is chance."]


def obe_crash_lines(rows: Sequence[Mapping[str, Any]], figure: str | None) -> list[str]:
    """RQ1 by misbehaviour type: TPR and episode detection rate at epsilon 0.05, OBEs against crashes."""
    if not rows:
        return []
    body = [[r["monitor"], r["type"], fmt(r["anomalous_windows"]), fmt(r["alarming"]), fmt(r["tpr@0.05"]),
             fmt(r["episodes"]), fmt(r["detected_episodes"]), fmt(r["detection_rate@0.05"])] for r in rows]
    lines = ["## RQ1 by misbehaviour type: OBEs against crashes", "",
             "Anomalous windows (strict labelling, all unexpected-condition runs) preceding an OBE or a crash: the "
             "share alarming at epsilon 0.05 (TPR), and the episodes with at least one alarming window before them "
             "(detection rate).", ""]
    lines += markdown_rows(("monitor", "type", "anomalous windows", "alarming", "TPR 0.05", "episodes",
                            "detected", "detection rate 0.05"), body)
    return lines + (["", f"![OBE vs crash]({figure})"] if figure else [])
