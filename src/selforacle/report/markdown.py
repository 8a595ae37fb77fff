"""report/report.md from a study's stored results (`selforacle.evaluation.study_results`), with its plots.

Nothing here computes a metric: the rows, curves and summaries come from the store and the report's CSVs; the
plots only draw them (a timeline filters the stored per-frame errors as the monitor does, to draw them).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from selforacle.evaluation.store import ResultsStore
from selforacle.report import plots
from selforacle.report.closed_loop import closed_loop_markdown, safety_cost_markdown
from selforacle.report.fresh import fresh_lines
from selforacle.report.paper import EPSILONS, comparison_markdown, why_they_differ
from selforacle.report.summary import summary_lines
from selforacle.report.tables import (
    GRID_COLUMNS,
    TITLES,
    condition_labels,
    cost_lines,
    fmt,
    grid_markdown,
    monitors_lines,
    obe_crash_lines,
    per_condition_lines,
    protocol_counts_markdown,
    protocol_table_markdown,
    study_step_seconds,
)

PROTOCOLS = ("strict", "paper", "nominal")
#: What to read from each plot: the line under it.
CAPTIONS = {
    "per_condition": "Read: a bar above its condition's chance mark tells that condition's anomalous windows from the "
                     "normal ones; the higher, the better.",
    "obe_vs_crash": "Read: the share of windows before OBEs and before crashes that alarm at epsilon 0.05, per "
                    "monitor; a gap shows which kind of misbehaviour a monitor foresees.",
    "rq2": "Read: how AUC-PRC changes as the monitor must warn earlier (a longer reaction period); a flatter line "
           "predicts further ahead.",
    "k": "Read: AUC-PRC and F1 at epsilon 0.05 against the filter length k; a peak marks the k that suits a monitor.",
    "curves": "Read: a curve above the dotted chance line separates anomalous from normal windows; ROC left, "
              "precision-recall right.",
    "timeline": "Read: each monitor's filtered score over its threshold along the run; a crossing before a red span "
                "is a prediction, one in calm driving a false alarm.",
}


def _csv(path: Path) -> pd.DataFrame:
    return pd.read_csv(path) if path.is_file() and path.stat().st_size else pd.DataFrame()


def figures(results: dict[str, Any], store: ResultsStore, report_dir: Path) -> dict[str, Any]:
    """Draw every plot of the report from the stored results; returns the PNG file names by figure."""
    out: dict[str, Any] = {}
    rq2, sweep = pd.DataFrame(results["rq2"]), pd.DataFrame(results["k_sweep"])
    if len(rq2):
        out["rq2"] = plots.rq2_plot(rq2, report_dir / "rq2.png")
    if len(sweep):
        out["k"] = plots.k_sweep_plot(sweep, report_dir / "k_sweep.png")
    points = _csv(report_dir / "curves.csv")
    if len(points):
        out["curves"] = plots.curves_plot(points, results["chance"], report_dir / "curves.png")
    per_condition = pd.DataFrame(results["per_condition"])
    if len(per_condition):
        out["per_condition"] = plots.grouped_bars(
            condition_labels(per_condition), "condition", "auc_prc", report_dir / "per_condition.png", chance="chance_auc_prc",
            title="RQ1: strict AUC-PRC per unexpected condition", ylabel="AUC-PRC (strict)")
    obe = pd.DataFrame(results["obe_vs_crash"])
    if len(obe) and obe["anomalous_windows"].sum():
        out["obe_vs_crash"] = plots.grouped_bars(
            obe, "type", "tpr@0.05", report_dir / "obe_vs_crash.png",
            title="RQ1: windows before OBEs and crashes alarming at epsilon 0.05", ylabel="TPR at epsilon 0.05")
    out["timelines"] = timelines(results, store, report_dir)
    return out


def timeline_file(run_label: str) -> str:
    """The timeline plot's file name for a run label: characters that a file name or a relative link cannot hold on
    every system (the colon of `road:SEED`, a path separator) become '-'."""
    return "timeline-" + re.sub(r"[^A-Za-z0-9._+-]", "-", run_label) + ".png"


def timelines(results: dict[str, Any], store: ResultsStore, report_dir: Path) -> list[str]:
    """Figure 1 of the paper for the runs the results chose: each monitor's stored errors against its theta."""
    names = []
    for item in results["timelines"]:
        truth = store.frames(item["setting_id"])
        series = {}
        for m in results["monitors"]:
            loss = store.scores(m["name"], [item["setting_id"]]).sort_values("frame")["loss"].to_numpy(dtype=float)
            if len(loss) == len(truth) and len(loss):
                series[m["name"]] = (loss, float(m["thetas"]["0.05"]), int(m["filter_k"]))
        if series:
            names.append(plots.timeline_plot(item["run"], truth, series, results["fps"],
                                             report_dir / timeline_file(item["run"])))
    return names


def figure_lines(alt: str, name: str, caption: str) -> list[str]:
    """A plot and its one-line caption (the caption line directly under the image)."""
    return [f"![{alt}]({name})", f"*{caption}*"]


#: The restart rule (`selforacle.restarts`), as the report states it.
RESTART_RULE = ("A restart of the car begins a new stream for every monitor, online and offline alike: its history "
                "(an LSTM's frames, a trend's baseline, the forecaster's run-start statistics), the filter and the "
                "alarm episode start again at the restart frame; the route's odometer carries on.")


def provenance_lines(invocations: list[dict[str, Any]], created: dict[str, Any]) -> list[str]:
    """What made the folder: each invocation of the study on it, oldest first, with the version and commit of the
    code that ran it (the store's creation only, for a store made before invocations were kept)."""
    if not invocations:
        return [f"Made by: not recorded (a store made before invocations were kept), created with selforacle "
                f"{created.get('selforacle_version', 'unknown')} at {created.get('created_utc', 'an unknown time')}.",
                ""]
    lines = ["Made by these invocations of the study on its folder (DIR), oldest first:", "",
             "| started (UTC) | selforacle | commit | command |", "|---|---|---|---|"]
    for inv in invocations:
        lines.append(f"| {inv.get('created_utc', 'n.a.')} | {inv.get('selforacle_version', 'n.a.')} | "
                     f"{inv.get('commit', 'not a git checkout')} | `{inv.get('command', 'n.a.')}` |")
    return lines + [""]


def header_lines(results: dict[str, Any], steps: pd.DataFrame, invocations: list[dict[str, Any]],
                 created: dict[str, Any]) -> list[str]:
    """The study's section: what made it, its grid and labelling, the time per step and the cost per monitor."""
    cfg, lab = results.get("config", {}), results["labelling"]
    times, parts = study_step_seconds(steps)
    lines = ["## Study", "", *provenance_lines(invocations, created)]
    if cfg:
        lines.append(f"Models {', '.join(cfg['models'])}; tracks {', '.join(cfg['tracks'])}; conditions "
                     f"{', '.join(cfg['conditions'])}; {cfg['laps']} lap(s) per run"
                     + (f" (at most {cfg['max_seconds']:.0f} s)" if cfg.get("max_seconds") else "")
                     + f"; quick: {cfg['quick']}."
                     + (f" Fresh roads (never fitted on): {', '.join(cfg['test_tracks'])}."
                        if cfg.get("test_tracks") else "")
                     + (" The forecaster also learnt from the training-track runs of the study folders "
                        f"{', '.join(cfg['forecaster_data'])} (never scored here)."
                        if cfg.get("forecaster_data") else ""))
    lines += [f"Labelling: window {lab['window']}, reaction {lab['reaction']}, healing {lab['healing']} frames at "
              f"{results['fps']:.1f} fps; each monitor's own filter k. {RESTART_RULE}", "",
              "Wall time per step (summed over the study's invocations): "
              + ", ".join(f"{k} {v:.0f} s" + _parts_text(parts.get(k, {})) for k, v in times.items())
              + f"; total {sum(times.values()):.0f} s.", ""]
    return lines + cost_lines(steps, sum(times.values()))


def _parts_text(parts: dict[str, float]) -> str:
    """' (of which forecaster 509 s)': the parts timed inside a step."""
    return f" (of which {', '.join(f'{k} {v:.0f} s' for k, v in parts.items())})" if parts else ""


def table1_lines(rows: list[dict[str, Any]]) -> list[str]:
    """Table 1, compact under each protocol, then its counts and both epsilons in a collapsible section."""
    lines = ["## Table 1", "",
             "The same windows under the three protocols (docs/evaluation.md): AUCs with 95% bootstrap intervals "
             "(resampling runs), TPR, FPR and F3 at epsilon 0.05 over the unexpected-condition runs; strict also gives "
             "the nominal FPR over the nominal runs; nominal counts the nominal runs' windows as its negatives. The "
             "road-level 95% intervals resample tracks instead, each drawn track with all its runs (every driving "
             "model and condition): the uncertainty on a road the study did not drive; none with one track.", ""]
    for protocol in PROTOCOLS:
        lines += [f"### Table 1, {TITLES[protocol]}", "", protocol_table_markdown(rows, protocol), ""]
    lines += ["<details>", "<summary>Table 1 in full: counts and rates at each epsilon (also in "
              "report/table1.csv)</summary>", ""]
    for protocol in PROTOCOLS:
        for eps in EPSILONS:
            lines += [f"### Table 1 counts, {TITLES[protocol]}, epsilon {eps}", "",
                      protocol_counts_markdown(rows, protocol, eps), ""]
    return lines + ["</details>", ""]


def render_markdown(results: dict[str, Any], store: ResultsStore, report_dir: Path) -> str:
    """The whole report as Markdown (the plots are written beside it): the summary first, then the tables."""
    rows, rq2 = results["rows"], pd.DataFrame(results["rq2"])
    fig = figures(results, store, report_dir)
    steps = store.steps()
    lines = ["# SelfOracle study report", "", *summary_lines(results, steps, PROTOCOLS), ""]
    lines += header_lines(results, steps, store.invocations(), store.provenance())
    lines += monitors_lines(results["monitors"])
    lines += ["", "## Misbehaviours per run (OBEs/crashes)", "", grid_markdown(stored_grid(results)).strip(), ""]
    lines += table1_lines(rows)
    lines += fresh_lines(results.get("fresh"), report_dir)
    lines += per_condition_lines(results["per_condition"], None)
    if "per_condition" in fig:
        lines += [""] + figure_lines("per-condition AUC-PRC", fig["per_condition"], CAPTIONS["per_condition"])
    lines += [""] + obe_crash_lines(results["obe_vs_crash"], None)
    if "obe_vs_crash" in fig:
        lines += [""] + figure_lines("OBE vs crash", fig["obe_vs_crash"], CAPTIONS["obe_vs_crash"])
    lines += ["", "## Nominal runs: per-frame alarm rate and false alarms per minute beside epsilon", "",
              "Per-frame rate: frames with filtered score >= theta among the scored frames of the nominal runs. False "
              "alarms per minute: starts of alarm streaks on the filtered scores per minute of nominal driving (each "
              "run's stored fps).", "",
              "| monitor | frame rate 0.05 | frame rate 0.01 | alarms/min 0.05 | alarms/min 0.01 |",
              "|---|---|---|---|---|"]
    for r in rows:
        if r["scope"] == "total":
            lines.append(f"| {r['monitor']} | {fmt(r['frame_alarm_rate@0.05'])} | {fmt(r['frame_alarm_rate@0.01'])} | "
                         f"{fmt(r['false_alarms_per_min@0.05'])} | {fmt(r['false_alarms_per_min@0.01'])} |")
    if "rq2" in fig:
        lines += ["", "## RQ2: prediction capability as the reaction period grows", "",
                  "AUC-PRC against the reaction period under each protocol (`report/rq2.csv`).", "",
                  *figure_lines("RQ2", fig["rq2"], CAPTIONS["rq2"])]
    if "k" in fig:
        lines += ["", "## Filter k sweep", "", *figure_lines("k sweep", fig["k"], CAPTIONS["k"])]
    if "curves" in fig:
        lines += ["", "## ROC and precision-recall curves (windows, total)", "",
                  "The dotted lines are chance: the diagonal (ROC) and the anomalous windows' share (PR).", "",
                  *figure_lines("curves", fig["curves"], CAPTIONS["curves"])]
    if fig["timelines"]:
        lines += ["", "## Timelines (paper, Figure 1)"]
        for t in fig["timelines"]:
            lines += ["", *figure_lines(t, t, CAPTIONS["timeline"])]
    lines += [""] + closed_loop_markdown(results["closed_loop"], report_dir)
    lines += [""] + safety_cost_markdown(results.get("safety_cost") or [], results["closed_loop"], report_dir,
                                         float(results.get("takeover_s", 1.5)),
                                         results.get("safety_cost_driven_runs") or [],
                                         results.get("estimate_split") or [])
    lines += [""] + why_they_differ(rows, dict(results["left_out"])) + comparison_markdown(rows, rq2)
    lines += ["", "Data: `results.sqlite` (schema in docs/evaluation.md; these results under its step "
              "`report/results`), `scores/<kind>.csv` (for `selforacle evaluate`), `report/table1.csv`, "
              "`report/rq2.csv`, `report/k_sweep.csv`, `report/per_condition.csv`, `report/obe_vs_crash.csv`, "
              "`report/curves.csv`, `datasheet.md`."]
    return "\n".join(lines) + "\n"


def stored_grid(results: dict[str, Any]) -> pd.DataFrame:
    grid = pd.DataFrame(results["grid"], columns=list(GRID_COLUMNS))
    return grid.astype({"seconds": np.float64}) if len(grid) else grid
