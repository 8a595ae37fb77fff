"""The study's evaluation and report: Table 1 as in the paper, the nominal alarm rate beside epsilon, RQ2 (AUC-PRC
against the reaction period), a sweep of the filter k, ROC and PR curves, per-run timelines, and the datasheet.

Metric rows and windows go to the results store; the report is one Markdown file with PNG plots beside it.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from selforacle.evaluation.labelling import label_scores
from selforacle.evaluation.metrics import (
    annotate,
    evaluate_grid,
    false_alarms_per_minute,
    frame_alarm_rate,
    grid_windows,
    metrics_at,
)
from selforacle.evaluation.protocol_tables import (
    TITLES,
    fmt,
    paper_left_out_share,
    protocol_cells,
    protocol_table_markdown,
    rq2_rows,
    why_they_differ,
    with_ci,
)
from selforacle.evaluation.protocols import PROTOCOLS
from selforacle.evaluation.scores_io import check_scores
from selforacle.fileio import atomic_write_csv, atomic_write_text

if TYPE_CHECKING:
    from selforacle.study.orchestrator import Study

EPSILONS = (0.05, 0.01)
K_SWEEP = (1, 2, 4, 6, 8, 12, 16, 24)
TABLE_COUNTS = ("tp", "fp", "tn", "fn", "tpr", "fpr", "f1", "precision")


class Evaluation:
    """Metrics of every monitor over the study's runs, per driving model and in total."""

    def __init__(self, study: Study, monitors: dict[str, Any]) -> None:
        from selforacle.monitors.registry import display_name_of

        self.study = study
        self.cfg = study.cfg
        self.store = study.store
        self.monitors = monitors
        self.names = {kind: display_name_of(m) for kind, m in monitors.items()}
        settings = self.store.settings()
        meta = settings.rename(columns={"id": "setting_id", "run": "direction"})[
            ["setting_id", "model", "track", "condition"]]
        self.scores = {kind: self.store.scores(self.names[kind]).merge(meta, on="setting_id", how="left")
                       for kind in monitors}
        self.windows: dict[str, pd.DataFrame] = {}
        self.fps = float(np.median([s.get("fps", 12.0) for s in settings["info"]])) if len(settings) else 12.0
        self.setting_fps = {int(i): float(info.get("fps", 12.0)) for i, info in
                            zip(settings.get("id", ()), settings.get("info", ()), strict=True)}
        self.left_out: dict[str, float | None] = {}

    def run_fps(self, scores: pd.DataFrame) -> dict[str, float]:
        """Frames per second of each run of a scores table, from the settings (12 where none is stored)."""
        return {run: self.setting_fps.get(int(sid), 12.0) for run, sid in zip(scores["run"], scores["setting_id"],
                                                                               strict=True)}

    def subset(self, kind: str, *, model: str | None, nominal: bool) -> pd.DataFrame:
        df = self.scores[kind]
        mask = (df["condition"] == "nominal") if nominal else (df["condition"] != "nominal")
        if model is not None:
            mask &= df["model"] == model
        return df[mask]

    def params(self, kind: str) -> dict[str, int]:
        return {"window": self.cfg.window, "reaction": self.cfg.reaction, "healing": self.cfg.healing,
                "filter_k": int(self.monitors[kind].filter_k_)}

    def _windows(self, scores: pd.DataFrame, params: dict[str, int]) -> pd.DataFrame | None:
        """The labelled, scored windows of a scores table (labelling does not depend on theta: done once)."""
        return label_scores(check_scores(scores), **params) if len(scores) else None

    def table_rows(self) -> list[dict[str, Any]]:
        """One row per (scope, monitor): AUCs and, per epsilon, the counts and the nominal FPR; stored too."""
        rows = []
        scopes = [*self.cfg.models, None]
        for scope in scopes:
            label = scope or "total"
            for kind, monitor in self.monitors.items():
                name, params = self.names[kind], self.params(kind)
                unexpected = self.subset(kind, model=scope, nominal=False)
                nominal = self.subset(kind, model=scope, nominal=True)
                unexpected_windows = self._windows(unexpected, params)
                nominal_windows = self._windows(nominal, params)
                row: dict[str, Any] = {"scope": label, "monitor": name}
                for eps in EPSILONS:
                    theta = monitor.threshold(eps)
                    m = metrics_at(unexpected_windows, theta) if unexpected_windows is not None else {}
                    n = metrics_at(nominal_windows, theta) if nominal_windows is not None else {}
                    if m:
                        self.store.put_metrics(name, f"{label}/unexpected", m, theta=theta, epsilon=eps, **params)
                    if n:
                        self.store.put_metrics(name, f"{label}/nominal", n, theta=theta, epsilon=eps, **params)
                    row["auc_prc"], row["auc_roc"] = m.get("auc_prc"), m.get("auc_roc")
                    for key in TABLE_COUNTS:
                        row[f"{key}@{eps}"] = m.get(key)
                    row[f"nominal_fpr@{eps}"] = n.get("fpr")
                    row[f"frame_alarm_rate@{eps}"] = (frame_alarm_rate(nominal, theta, filter_k=params["filter_k"])
                                                      if len(nominal) else None)
                    row[f"false_alarms_per_min@{eps}"] = (
                        false_alarms_per_minute(nominal, theta, self.run_fps(nominal), filter_k=params["filter_k"])
                        if len(nominal) else None)
                    if scope is None and eps == EPSILONS[0] and unexpected_windows is not None \
                            and len(unexpected_windows):
                        windows = annotate(unexpected_windows, theta)
                        self._store_windows(name, unexpected, windows, params)
                        self.windows[name] = windows
                        self.left_out[name] = paper_left_out_share(unexpected_windows)
                row.update(protocol_cells(unexpected_windows, nominal_windows,
                                          {eps: monitor.threshold(eps) for eps in EPSILONS}, seed=self.cfg.seed))
                rows.append(row)
        return rows

    def _store_windows(self, name: str, scores: pd.DataFrame, windows: pd.DataFrame, params: dict) -> None:
        ids = dict(zip(scores["run"], scores["setting_id"], strict=False))
        for run, part in windows.groupby("run"):
            self.store.put_windows(int(ids[run]), name, part, **params)

    def rq2(self) -> pd.DataFrame:
        """AUC-PRC of every monitor against reaction periods of 1..10 s under each protocol (total)."""
        rows = []
        reactions = sorted({max(1, round(s * self.fps)) for s in range(1, 11)})
        for kind, monitor in self.monitors.items():
            df = self.subset(kind, model=None, nominal=False)
            if not len(df):
                continue
            nominal = self.subset(kind, model=None, nominal=True)
            grid = {"reactions": reactions, "filter_ks": [monitor.filter_k_], "window": self.cfg.window,
                    "healing": self.cfg.healing}
            unexpected = [(r, w) for _, r, w in grid_windows(df, **grid)]
            nominal_windows = {r: w for _, r, w in grid_windows(nominal, **grid)} if len(nominal) else {}
            rows += rq2_rows(self.names[kind], unexpected, nominal_windows, monitor.threshold(0.05), self.fps)
        return pd.DataFrame(rows)

    def k_sweep(self) -> pd.DataFrame:
        rows = []
        for kind, monitor in self.monitors.items():
            df = self.subset(kind, model=None, nominal=False)
            if not len(df):
                continue
            grid = evaluate_grid(df, [monitor.threshold(0.05)], reactions=[self.cfg.reaction], filter_ks=K_SWEEP,
                                 window=self.cfg.window, healing=self.cfg.healing)
            for r in grid.itertuples(index=False):
                rows.append({"monitor": self.names[kind], "filter_k": r.filter_k, "auc_prc": r.auc_prc,
                             "auc_roc": r.auc_roc, "f1": r.f1, "fpr": r.fpr, "tpr": r.tpr})
        return pd.DataFrame(rows)


def datasheet_markdown(grid: pd.DataFrame) -> str:
    """The dataset's datasheet: episodes (OBEs, crashes) and frames per driving model, track and condition."""
    lines = ["# Datasheet: the study's labelled recordings", "",
             "Each simulation is one Udacity-format recording under `grid/recordings/<model>-<track>-<condition>/`"
             " (`driving_log.csv` + `IMG/`), with per-frame `misbehaviour`, `crashed`, `obe`, `cte`, `intensity`"
             " and `daylight` columns (see docs/simulator.md). A misbehaviour episode is a maximal run of"
             " misbehaviour frames; it is a crash when any of its frames has `crashed` set, else an OBE.", "",
             "| model | track | condition | frames | simulated s | OBEs | crashes |", "|---|---|---|---|---|---|---|"]
    for r in grid.itertuples(index=False):
        lines.append(f"| {r.model} | {r.track} | {r.condition} | {int(r.frames):,} | {float(r.seconds):.0f} | "
                     f"{int(r.obes)} | {int(r.crashes)} |")
    lines += ["", f"Totals: {len(grid)} recordings, {int(grid['frames'].sum()):,} frames, "
              f"{int(grid['obes'].sum())} OBEs and {int(grid['crashes'].sum())} crashes "
              f"({int(grid['misbehaviours'].sum())} episodes)."]
    by = grid.groupby("condition", sort=False)[["obes", "crashes"]].sum()
    lines += ["", "| condition | OBEs | crashes |", "|---|---|---|"]
    lines += [f"| {c} | {int(v.obes)} | {int(v.crashes)} |" for c, v in by.iterrows()]
    return "\n".join(lines) + "\n"


def _timeline_runs(grid: pd.DataFrame, limit: int = 4) -> list[tuple[str, str, str, str]]:
    """Runs to draw, as (model, track, condition, direction): the non-nominal runs with the most misbehaviours,
    one per condition, plus one nominal run."""
    unexpected = grid[grid["condition"] != "nominal"].sort_values("misbehaviours", ascending=False)
    picked = unexpected.drop_duplicates("condition").head(limit - 1)
    nominal = grid[grid["condition"] == "nominal"].head(1)
    chosen = pd.concat([picked, nominal])
    return list(chosen[["model", "track", "condition", "direction"]].itertuples(index=False, name=None))


def write_report(study: Study, monitors: dict[str, Any], grid: pd.DataFrame) -> Path:
    """Evaluate every monitor, write the SCORES.csv files, the plots, the datasheet and report.md."""
    from selforacle.evaluation import plots

    out = study.out
    report_dir = out / "report"
    report_dir.mkdir(parents=True, exist_ok=True)
    ev = Evaluation(study, monitors)
    for kind, df in ev.scores.items():
        atomic_write_csv(out / "scores" / f"{kind}.csv", df[["run", "frame", "misbehaviour", "loss"]])
    rows = ev.table_rows()
    rq2 = ev.rq2()
    sweep = ev.k_sweep()
    atomic_write_csv(report_dir / "table1.csv", pd.DataFrame(rows))
    atomic_write_csv(report_dir / "rq2.csv", rq2)
    atomic_write_csv(report_dir / "k_sweep.csv", sweep)
    figures = {}
    if len(rq2):
        figures["rq2"] = plots.rq2_plot(rq2, report_dir / "rq2.png")
    if len(sweep):
        figures["k"] = plots.k_sweep_plot(sweep, report_dir / "k_sweep.png")
    if ev.windows:
        figures["curves"] = plots.curves_plot(ev.windows, report_dir / "curves.png")
    timelines = []
    for model, track, condition, direction in _timeline_runs(grid):
        sid = ev.store.setting_id(model, track, condition, direction)
        if sid is None:
            continue
        run = f"{model}-{track}-{condition}"
        truth = ev.store.frames(sid)
        series = {}
        for kind, m in monitors.items():
            df = ev.scores[kind]
            loss = df[df["setting_id"] == sid].sort_values("frame")["loss"].to_numpy(dtype=float)
            if len(loss) == len(truth):
                series[ev.names[kind]] = (loss, m.threshold(0.05), int(m.filter_k_))
        if series:
            timelines.append(plots.timeline_plot(run, truth, series, ev.fps, report_dir / f"timeline-{run}.png"))
    atomic_write_text(out / "datasheet.md", datasheet_markdown(grid))
    text = render_markdown(study, ev, rows, rq2, sweep, grid, figures, timelines)
    path = report_dir / "report.md"
    atomic_write_text(path, text)
    return path

#: The paper's Table 1 totals (AUC-PRC, AUC-ROC, nominal FPR at 0.05 and 0.01), for the comparison section.
PAPER_TOTALS = {
    "VAE": (0.320, 0.924, 0.046, 0.002), "DAE": (0.301, 0.911, 0.045, 0.009), "SAE": (0.312, 0.907, 0.052, 0.002),
    "CAE": (0.255, 0.864, 0.022, 0.0), "LSTM": (0.329, 0.915, 0.0, 0.0), "DeepRoad": (0.159, 0.799, 0.054, 0.040),
}


def _paper_key(name: str) -> str:
    return "DeepRoad" if name.startswith("DeepRoad") else name


def comparison_markdown(rows: list[dict[str, Any]], rq2: pd.DataFrame) -> list[str]:
    """Where this study agrees or disagrees with the paper, decided from the numbers: the paper-protocol totals
    (the metric the paper's Table 1 used) beside the paper's, monitor by monitor."""
    total = [r for r in rows if r["scope"] == "total"]
    lines = ["## Agreement with the paper", ""]
    if not total:
        return lines + ["No results."]

    def prc(r: dict[str, Any]) -> float:
        value = r.get("paper/auc_prc")
        return -1.0 if value is None or math.isnan(value) else value

    ranked = sorted(total, key=lambda r: -prc(r))
    lines += ["AUCs under the paper protocol (the 2020 scripts' sweep, which the paper's Table 1 reports) with 95% "
              "bootstrap intervals over runs, beside the paper's Table 1 totals; the strict AUCs for reference.", "",
              "| monitor | AUC-PRC paper protocol | paper | AUC-ROC paper protocol | paper | AUC-PRC strict | "
              "AUC-ROC strict | nominal FPR 0.05 here | paper |", "|---|---|---|---|---|---|---|---|---|"]
    for r in ranked:
        p = PAPER_TOTALS.get(_paper_key(r["monitor"]))
        paper = [fmt(v) for v in p] if p else ["n.a."] * 4
        lines.append(f"| {r['monitor']} | {with_ci(r, 'paper', 'auc_prc')} | {paper[0]} | "
                     f"{with_ci(r, 'paper', 'auc_roc')} | {paper[1]} | {fmt(r.get('strict/auc_prc'))} | "
                     f"{fmt(r.get('strict/auc_roc'))} | {fmt(r.get('nominal_fpr@0.05'))} | {paper[2]} |")
    lines.append("")
    if prc(ranked[0]) < 0:
        lines.append("- **RQ1 (effectiveness).** No AUC: the unexpected-condition runs have no anomalous window "
                     "(no misbehaviour far enough into a run), or too few windows for the paper's sweep, so nothing "
                     "can be compared with the paper.")
    else:
        lines.append(f"- **RQ1 (effectiveness).** Best AUC-PRC under the paper protocol here: "
                     f"{ranked[0]['monitor']}. In the paper LSTM (0.329) and VAE (0.320) were best and CAE the weakest "
                     f"autoencoder; here the order is {', '.join(r['monitor'] for r in ranked)}.")
    checks = []
    for r in total:
        for eps in EPSILONS:
            fpr = r.get(f"nominal_fpr@{eps}")
            if fpr is not None:
                checks.append(f"{r['monitor']} {fpr:.3f} at {eps}")
    lines.append("- **Gamma model (nominal FPR beside epsilon).** " + ("; ".join(checks) or "no nominal runs") +
                 ". The paper found values near epsilon at 0.05 and near zero at 0.01; window FPR is not a per-frame "
                 "rate (a window alarms when any of its 30 frames does), see the per-frame alarm rates above.")
    if len(rq2):
        trend = []
        paper_rq2 = rq2[rq2["protocol"] == "paper"] if "protocol" in rq2 else rq2
        for name, part in paper_rq2.groupby("monitor", sort=False):
            vals = part["auc_prc"].dropna().to_numpy()
            if len(vals) >= 2:
                trend.append(f"{name} {vals[0]:.3f} at {part['reaction_s'].iloc[0]:.0f} s -> {vals[-1]:.3f} at "
                             f"{part['reaction_s'].iloc[-1]:.0f} s")
        lines.append("- **RQ2 (prediction over time, paper protocol).** " + ("; ".join(trend) or "no AUC-PRC defined")
                     + ". The paper reports AUC-PRC decreasing as the reaction period grows, with useful prediction "
                     "several seconds ahead.")
    deeproad = [r for r in total if r["monitor"].startswith("DeepRoad")]
    if deeproad:
        d = deeproad[0]
        others = [prc(r) for r in total if not r["monitor"].startswith("DeepRoad") and prc(r) >= 0]
        verdict = "below" if others and prc(d) >= 0 and prc(d) < max(others) else "not below"
        lines.append(f"- **RQ3 (DeepRoad).** {d['monitor']}: AUC-PRC {with_ci(d, 'paper', 'auc_prc')} (paper "
                     f"protocol), {verdict} the best autoencoder; the paper found DeepRoad clearly worse (0.159 vs "
                     "0.329) and far more expensive. "
                     + ("This row used a stand-in, not ImageNet VGG19: it is not DeepRoad."
                        if "stand-in" in d["monitor"] else ""))
    else:
        lines.append("- **RQ3 (DeepRoad).** Not run: no VGG19 weights and no stand-in were given.")
    return lines


def cost_lines(steps: pd.DataFrame, total_s: float) -> list[str]:
    """Training and scoring seconds per monitor (the study's `cost/...` steps) and their share of the study."""
    cost: dict[str, dict[str, float]] = {}
    for key, info in zip(steps.get("key", ()), steps.get("info", ()), strict=True):
        if key.startswith("cost/"):
            _, what, name = key.split("/", 2)
            cost.setdefault(name, {})[what] = float(info.get("seconds", 0.0))
    if not cost:
        return []
    lines = ["## Cost per monitor", "",
             "Seconds of wall time on this machine, summed over sessions: training (fit and calibration), decoding "
             "the recordings for scoring (split between the monitors sharing a decode) and scoring; share of the "
             "whole study's time.", "",
             "| monitor | training s | decode s | scoring s | total s | share of study |", "|---|---|---|---|---|---|"]
    for name, c in cost.items():
        total = c.get("train", 0.0) + c.get("decode", 0.0) + c.get("score", 0.0)
        share = f"{total / total_s:.1%}" if total_s else "n/a"
        lines.append(f"| {name} | {c.get('train', 0.0):.0f} | {c.get('decode', 0.0):.0f} | {c.get('score', 0.0):.0f} "
                     f"| {total:.0f} | {share} |")
    return lines + [""]


def render_markdown(study: Study, ev: Evaluation, rows, rq2, sweep, grid, figures, timelines) -> str:
    from selforacle.study.grid import markdown_table

    cfg = study.config_summary()
    steps = study.store.steps()
    times = {k.removeprefix("time/"): v.get("seconds") for k, v in zip(steps["key"], steps["info"], strict=True)
             if k.startswith("time/")} if len(steps) else {}
    lines = ["# SelfOracle study report", "",
             f"Models {', '.join(cfg['models'])}; tracks {', '.join(cfg['tracks'])}; conditions "
             f"{', '.join(cfg['conditions'])}; {cfg['laps']} lap(s) per run"
             + (f" (at most {cfg['max_seconds']:.0f} s)" if cfg["max_seconds"] else "") + f"; quick: {cfg['quick']}.",
             f"Labelling: window {cfg['window']}, reaction {cfg['reaction']}, healing {cfg['healing']} frames at "
             f"{ev.fps:.1f} fps; each monitor's own filter k.", "",
             "Wall time per step (summed over sessions): "
             + ", ".join(f"{k} {v:.0f} s" for k, v in times.items() if v is not None)
             + f"; total {sum(v for v in times.values() if v):.0f} s.", ""]
    lines += cost_lines(steps, sum(v for v in times.values() if v))
    lines += ["## Monitors", "", "| monitor | kind | filter k | theta 0.05 | theta 0.01 | gamma fit |", "|---|---|---|---|---|---|"]
    for kind, m in ev.monitors.items():
        lines.append(f"| {ev.names[kind]} | {kind} | {m.filter_k_} | {m.threshold(0.05):.5g} | {m.threshold(0.01):.5g} | "
                     f"{m.gamma_.describe()} |")
    deeproad = [n for n in ev.names.values() if n.startswith("DeepRoad")]
    if deeproad:
        m = ev.monitors.get("deeproad")
        lines += ["", f"DeepRoad rows: {deeproad[0]}; settings "
                  f"{ {k: m.get_params()[k] for k in ('input_size', 'score_stride', 'pca_frames') if k in m.get_params()} }."]
    lines += ["", "## Misbehaviours per run (OBEs/crashes)", "", markdown_table(grid).strip(), "",
              "## Table 1", "",
              "The same windows under the three protocols (docs/evaluation.md): AUCs with 95% bootstrap intervals "
              "(resampling runs), counts at each epsilon over the unexpected-condition runs; strict also gives the "
              "nominal FPR over the nominal runs; nominal counts the nominal runs' windows as its negatives.", ""]
    for protocol in PROTOCOLS:
        lines += [f"### Table 1, {TITLES[protocol]}", "", protocol_table_markdown(rows, protocol, EPSILONS), ""]
    lines += ["## Nominal runs: per-frame alarm rate and false alarms per minute beside epsilon", "",
              "Per-frame rate: frames with filtered score >= theta among the scored frames of the nominal runs. False "
              "alarms per minute: starts of alarm streaks on the filtered scores per minute of nominal driving (each "
              "run's stored fps).", "",
              "| monitor | frame rate 0.05 | frame rate 0.01 | alarms/min 0.05 | alarms/min 0.01 |",
              "|---|---|---|---|---|"]
    for r in rows:
        if r["scope"] == "total":
            lines.append(f"| {r['monitor']} | {fmt(r['frame_alarm_rate@0.05'])} | {fmt(r['frame_alarm_rate@0.01'])} | "
                         f"{fmt(r['false_alarms_per_min@0.05'])} | {fmt(r['false_alarms_per_min@0.01'])} |")
    if "rq2" in figures:
        lines += ["", "## RQ2: prediction capability as the reaction period grows", "",
                  "AUC-PRC against the reaction period under each protocol (`report/rq2.csv`).", "",
                  f"![RQ2]({figures['rq2']})"]
    if "k" in figures:
        lines += ["", "## Filter k sweep", "", f"![k sweep]({figures['k']})"]
    if "curves" in figures:
        lines += ["", "## ROC and precision-recall curves (windows, total)", "", f"![curves]({figures['curves']})"]
    if timelines:
        lines += ["", "## Timelines (paper, Figure 1)", ""] + [f"![{t}]({t})" for t in timelines]
    from selforacle.evaluation.closed_loop_report import closed_loop_markdown

    lines += [""] + closed_loop_markdown(study.store, study.out / "report")
    lines += [""] + why_they_differ(rows, ev.left_out) + comparison_markdown(rows, rq2)
    lines += ["", "Data: `results.sqlite` (schema in docs/evaluation.md), `scores/<kind>.csv` (for `selforacle "
              "evaluate`), `report/table1.csv`, `report/rq2.csv`, `report/k_sweep.csv`, `datasheet.md`."]
    return "\n".join(lines) + "\n"
