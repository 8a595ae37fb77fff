"""The study's results, computed once and stored: Table 1 under the three protocols with bootstrap intervals, the
nominal alarm rates, RQ2, the filter-k sweep, per-condition and OBE-vs-crash rows, the curves, the closed-loop
summaries and what the timelines draw.

Fed the results store, each monitor's `MonitorInfo` (name, filter k, thresholds), the labelling parameters, the
driving models and the seed: not the study. Everything the report renders goes to the store (step
`report/results`, a JSON info: `ResultsStore.put_results`) and to files under OUT (report/*.csv, scores/<kind>.csv), so `selforacle.report`
renders without recomputing a metric and without the monitors.
"""

from __future__ import annotations

import json
from collections.abc import Collection, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from selforacle.evaluation.closed_loop_results import closed_loop_tables
from selforacle.evaluation.closed_loop_results import results as closed_loop_rows
from selforacle.evaluation.labelling import label_scores
from selforacle.evaluation.metrics import (
    annotate,
    curves,
    false_alarms_per_minute,
    frame_alarm_rate,
    metrics_at,
)
from selforacle.evaluation.parallel import Mapper, cells_job, job_mapper, k_sweep_job, rq2_job, serial
from selforacle.evaluation.protocol_tables import paper_left_out_share, protocol_cells, run_tracks
from selforacle.evaluation.scores_io import check_scores
from selforacle.evaluation.store import ResultsStore
from selforacle.fileio import atomic_write_csv
from selforacle.healing import TAKEOVER_S
from selforacle.labels import ANOMALOUS, episodes
from selforacle.sim.conditions import ALL_CONDITIONS, STRESSOR_GROUP, STRESSORS

EPSILONS = (0.05, 0.01)
#: Table 1's scope and the per-condition group of the stressor runs (their images stay nominal).
STRESSOR_SCOPE = STRESSOR_GROUP
WEATHER_GROUP = "weather and light"
K_SWEEP = (1, 2, 4, 6, 8, 12, 16, 24)
TABLE_COUNTS = ("tp", "fp", "tn", "fn", "tpr", "fpr", "f1", "precision")
#: Parameters of a DeepRoad monitor the report names.
DEEPROAD_SETTINGS = ("input_size", "score_stride", "pca_frames")


@dataclass(frozen=True)
class Labelling:
    """Window, reaction and healing periods in frames (the study's labelling)."""

    window: int = 30
    reaction: int = 50
    healing: int = 60


@dataclass(frozen=True)
class MonitorInfo:
    """What the evaluation and the report need of a trained monitor: no model, only numbers."""

    kind: str
    name: str
    filter_k: int
    thetas: dict[float, float]
    gamma: str = ""
    params: dict[str, Any] = field(default_factory=dict)
    #: What made the monitor file (selforacle version, seed, torch, time): `selforacle.provenance`.
    provenance: dict[str, Any] = field(default_factory=dict)
    #: A white-box kind (the registry's flag): it reads the driving model, not the frame.
    white_box: bool = False

    def threshold(self, epsilon: float) -> float:
        return float(self.thetas[epsilon])

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "thetas": {str(e): t for e, t in self.thetas.items()}}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> MonitorInfo:
        return cls(**{**data, "thetas": {float(e): float(t) for e, t in data["thetas"].items()}})


def monitor_info(kind: str, monitor: Any, epsilons: Sequence[float] = EPSILONS) -> MonitorInfo:
    """The `MonitorInfo` of a fitted monitor (any object with threshold, filter_k_, gamma_, get_params)."""
    from selforacle.monitors.registry import display_name_of, white_box_kinds

    gamma = getattr(monitor, "gamma_", None)
    params = json.loads(json.dumps(monitor.get_params() if hasattr(monitor, "get_params") else {}, default=str))
    members = getattr(monitor, "members", None)  # a white-box kind: one monitor per driving model, one provenance
    made = getattr(monitor, "provenance_", None)
    if not made and members:
        made = getattr(next(iter(members.values())), "provenance_", None)
    provenance = json.loads(json.dumps(made or {}, default=str))
    return MonitorInfo(kind, display_name_of(monitor), int(monitor.filter_k_),
                       {float(e): float(monitor.threshold(e)) for e in epsilons},
                       gamma.describe() if gamma is not None else "", params, provenance,
                       kind in white_box_kinds())


def _records(df: pd.DataFrame) -> list[dict[str, Any]]:
    return json.loads(df.to_json(orient="records")) if len(df) else []


class Evaluation:
    """Metrics of every monitor over a study's stored runs, per driving model and in total."""

    def __init__(self, store: ResultsStore, monitors: Mapping[str, MonitorInfo], labelling: Labelling, *,
                 models: Sequence[str] = (), seed: int = 0, tracks: Collection[str] | None = None,
                 store_prefix: str = "", mapper: Mapper = serial,
                 scores: Mapping[str, pd.DataFrame] | None = None) -> None:
        """`tracks`: evaluate only the runs of these tracks (None: every run); `store_prefix`: before the scope of
        the metrics this evaluation stores (the fresh roads' apart from the training tracks'); `mapper`: runs the
        independent pieces (`selforacle.evaluation.parallel`); `scores`: every run's scores per kind, as another
        evaluation of the store holds them (read from the store when None)."""
        self.store, self.monitors, self.labelling = store, dict(monitors), labelling
        self.models, self.seed, self.store_prefix, self.map = tuple(models), seed, store_prefix, mapper
        self.names = {kind: m.name for kind, m in self.monitors.items()}
        settings = store.settings()
        meta = settings.rename(columns={"id": "setting_id"})[["setting_id", "model", "track", "condition"]]
        self.all_scores = dict(scores) if scores is not None else {
            kind: store.scores(m.name).merge(meta, on="setting_id", how="inner") for kind, m in self.monitors.items()}
        if tracks is not None:
            settings = settings[settings["track"].isin(list(tracks))]
        kept = settings["id"].to_numpy()
        self.scores = {kind: df if tracks is None else df[df["setting_id"].isin(kept)].reset_index(drop=True)
                       for kind, df in self.all_scores.items()}
        self.windows: dict[str, pd.DataFrame] = {}  # total unexpected windows at epsilon 0.05, per monitor name
        self.stressor_windows: dict[str, pd.DataFrame] = {}  # the same over the stressor runs
        self.fps = float(np.median([s.get("fps", 12.0) for s in settings["info"]])) if len(settings) else 12.0
        self.setting_fps = {int(i): float(info.get("fps", 12.0)) for i, info in
                            zip(settings.get("id", ()), settings.get("info", ()), strict=True)}
        self.left_out: dict[str, float | None] = {}

    def run_fps(self, scores: pd.DataFrame) -> dict[str, float]:
        """Frames per second of each run of a scores table, from the settings (12 where none is stored)."""
        return {run: self.setting_fps.get(int(sid), 12.0)
                for run, sid in zip(scores["run"], scores["setting_id"], strict=True)}

    def subset(self, kind: str, *, model: str | None, nominal: bool, stressors: bool = False) -> pd.DataFrame:
        """A monitor's scores of the nominal runs, or of the unexpected runs: those under weather and light
        (the paper's conditions), or with `stressors` those under a stressor (kept apart: the image is nominal)."""
        df = self.scores[kind]
        stressed = df["condition"].isin(STRESSORS)
        mask = (df["condition"] == "nominal") if nominal else (df["condition"] != "nominal") & (stressed == stressors)
        if model is not None:
            mask &= df["model"] == model
        return df[mask]

    def params(self, kind: str) -> dict[str, int]:
        return {**asdict(self.labelling), "filter_k": int(self.monitors[kind].filter_k)}

    def labelled(self, scores: pd.DataFrame, params: Mapping[str, int]) -> pd.DataFrame | None:
        """The labelled, scored windows of a scores table (labelling does not depend on theta: done once)."""
        return label_scores(check_scores(scores), **params) if len(scores) else None

    def strict_auc_prc(self, kind: str) -> float | None:
        """AUC-PRC (strict) of one monitor over all unexpected-condition runs."""
        windows = self.labelled(self.subset(kind, model=None, nominal=False), self.params(kind))
        return metrics_at(windows, self.monitors[kind].threshold(EPSILONS[0])).get("auc_prc") \
            if windows is not None else None

    def has_stressor_runs(self) -> bool:
        return any(df["condition"].isin(STRESSORS).any() for df in self.scores.values())

    def table_rows(self) -> list[dict[str, Any]]:
        """One row per (scope, monitor): AUCs with run- and road-level intervals and, per epsilon, the counts and
        the nominal FPR; stored too. The scopes are each driving model, the total (weather and light), and
        `STRESSOR_SCOPE` (every model's stressor runs) when there are any."""
        rows, cell_jobs = [], []
        scopes: list[tuple[str | None, bool]] = [(m, False) for m in self.models] + [(None, False)]
        if self.has_stressor_runs():
            scopes.append((None, True))
        for scope, stressors in scopes:
            label = STRESSOR_SCOPE if stressors else scope or "total"
            for kind, monitor in self.monitors.items():
                name, params = self.names[kind], self.params(kind)
                unexpected = self.subset(kind, model=scope, nominal=False, stressors=stressors)
                nominal = self.subset(kind, model=scope, nominal=True)
                unexpected_windows, nominal_windows = self.labelled(unexpected, params), self.labelled(nominal, params)
                row: dict[str, Any] = {"scope": label, "monitor": name}
                for eps in EPSILONS:
                    theta = monitor.threshold(eps)
                    m = metrics_at(unexpected_windows, theta) if unexpected_windows is not None else {}
                    n = metrics_at(nominal_windows, theta) if nominal_windows is not None else {}
                    scope_key = f"{self.store_prefix}{label}"
                    if m:
                        self.store.put_metrics(name, f"{scope_key}/unexpected", m, theta=theta, epsilon=eps, **params)
                    if n:
                        self.store.put_metrics(name, f"{scope_key}/nominal", n, theta=theta, epsilon=eps, **params)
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
                        if stressors:
                            self.stressor_windows[name] = windows
                        else:
                            self.windows[name] = windows
                            self.left_out[name] = paper_left_out_share(unexpected_windows)
                cell_jobs.append((unexpected_windows, nominal_windows, monitor.thetas, self.seed,
                                  run_tracks(unexpected, nominal)))
                rows.append(row)
        for row, cells in zip(rows, self.map(cells_job, cell_jobs), strict=True):
            row.update(cells)
        return rows

    def _store_windows(self, name: str, scores: pd.DataFrame, windows: pd.DataFrame, params: dict) -> None:
        ids = dict(zip(scores["run"], scores["setting_id"], strict=False))
        for run, part in windows.groupby("run"):
            self.store.put_windows(int(ids[run]), name, part, **params)

    def rq2(self) -> pd.DataFrame:
        """AUC-PRC of every monitor against reaction periods of 1..10 s under each protocol (total)."""
        jobs = []
        reactions = sorted({max(1, round(s * self.fps)) for s in range(1, 11)})
        for kind, monitor in self.monitors.items():
            df = self.subset(kind, model=None, nominal=False)
            if not len(df):
                continue
            grid = {"reactions": reactions, "filter_ks": [monitor.filter_k], "window": self.labelling.window,
                    "healing": self.labelling.healing}
            jobs.append((self.names[kind], df, self.subset(kind, model=None, nominal=True), grid,
                         monitor.threshold(0.05), self.fps))
        return pd.DataFrame([row for rows in self.map(rq2_job, jobs) for row in rows])

    def k_sweep(self) -> pd.DataFrame:
        """AUCs, F1, TPR and FPR (strict, epsilon 0.05) of every monitor for the filter lengths `K_SWEEP`."""
        kinds = [k for k in self.monitors if len(self.subset(k, model=None, nominal=False))]
        jobs = [(self.subset(k, model=None, nominal=False), self.monitors[k].threshold(0.05),
                 self.labelling.reaction, K_SWEEP, self.labelling.window, self.labelling.healing) for k in kinds]
        rows = []
        for kind, grid in zip(kinds, self.map(k_sweep_job, jobs), strict=True):
            for r in grid.itertuples(index=False):
                rows.append({"monitor": self.names[kind], "filter_k": r.filter_k, "auc_prc": r.auc_prc,
                             "auc_roc": r.auc_roc, "f1": r.f1, "fpr": r.fpr, "tpr": r.tpr})
        return pd.DataFrame(rows)

    def per_condition(self) -> pd.DataFrame:
        """Strict AUC-PRC and AUC-ROC per unexpected condition and monitor, over every driving model and track,
        with the anomalous windows' share (the AUC-PRC of chance) and the condition's group (`WEATHER_GROUP` or
        `STRESSOR_SCOPE`). Needs `table_rows` first (its windows)."""
        rows = []
        for group, by_monitor in ((WEATHER_GROUP, self.windows), (STRESSOR_SCOPE, self.stressor_windows)):
            for name, windows in by_monitor.items():
                condition = windows["run"].str.split("/").str[2]
                for c, part in windows.groupby(condition, sort=False):
                    m = metrics_at(part, self.monitors[self._kind(name)].threshold(EPSILONS[0]))
                    n_anom = int((part["kind"] == ANOMALOUS).sum())
                    rows.append({"condition": c, "group": group, "monitor": name, "auc_prc": m["auc_prc"],
                                 "auc_roc": m["auc_roc"], "tpr@0.05": m["tpr"], "anomalous_windows": n_anom,
                                 "windows": len(part), "chance_auc_prc": n_anom / len(part) if len(part) else None})
        table = pd.DataFrame(rows, columns=["condition", "group", "monitor", "auc_prc", "auc_roc", "tpr@0.05",
                                            "anomalous_windows", "windows", "chance_auc_prc"])
        order = {c: i for i, c in enumerate(ALL_CONDITIONS)}
        return table.sort_values("condition", key=lambda c: c.map(lambda v: order.get(v, len(order))), kind="stable")

    def _kind(self, name: str) -> str:
        return next(k for k, n in self.names.items() if n == name)

    def obe_vs_crash(self) -> pd.DataFrame:
        """Per monitor and misbehaviour type (OBE or crash): the anomalous windows preceding such episodes, the
        ones alarming at epsilon 0.05 (TPR) and the episodes with an alarming window (detection rate). Needs
        `table_rows` first."""
        settings = self.store.settings()
        ids = dict(zip(settings["label"], settings["id"], strict=True))
        types: dict[str, dict[int, str]] = {}
        for run in {r for w in self.windows.values() for r in w["run"].unique()}:
            truth = self.store.frames(ids[run]) if run in ids else pd.DataFrame()
            types[run] = episode_types(truth)
        rows = []
        for name, windows in self.windows.items():
            anomalous = windows[windows["kind"] == ANOMALOUS]
            start = anomalous["last_pos"].to_numpy() + self.labelling.reaction + 1
            kind = [types[r].get(int(s), "unknown") for r, s in zip(anomalous["run"], start, strict=True)]
            part = pd.DataFrame({"type": kind, "alarm": anomalous["alarm"].to_numpy(), "episode": list(
                zip(anomalous["run"], start, strict=True))})
            for t in ("OBE", "crash"):
                sel = part[part["type"] == t]
                episodes_hit = sel.groupby("episode")["alarm"].any()
                rows.append({"monitor": name, "type": t, "anomalous_windows": len(sel),
                             "alarming": int(sel["alarm"].sum()),
                             "tpr@0.05": float(sel["alarm"].mean()) if len(sel) else None,
                             "episodes": len(episodes_hit),
                             "detected_episodes": int(episodes_hit.sum()),
                             "detection_rate@0.05": float(episodes_hit.mean()) if len(episodes_hit) else None})
        return pd.DataFrame(rows)

    def curve_points(self) -> tuple[pd.DataFrame, dict[str, float]]:
        """ROC and PR points of each monitor's total windows (columns monitor, curve, x, y) and each monitor's
        anomalous share of windows (the PR curve of chance)."""
        parts, chance = [], {}
        for name, w in self.windows.items():
            roc, pr = curves(w)
            if roc.empty:
                continue
            chance[name] = float((w["kind"] == ANOMALOUS).mean())
            parts.append(pd.DataFrame({"monitor": name, "curve": "roc", "x": roc["fpr"], "y": roc["tpr"]}))
            parts.append(pd.DataFrame({"monitor": name, "curve": "pr", "x": pr["recall"], "y": pr["precision"]}))
        points = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=["monitor", "curve", "x", "y"])
        return points, chance


def episode_types(truth: pd.DataFrame) -> dict[int, str]:
    """Start position -> 'crash' or 'OBE' of each misbehaviour episode of a run's ground truth (frame order)."""
    if truth.empty:
        return {}
    m = truth["misbehaviour"].to_numpy() > 0
    crashed = pd.to_numeric(truth["crashed"], errors="coerce").fillna(0).to_numpy() > 0
    starts, ends = episodes(m)
    return {int(s): "crash" if crashed[s:e + 1].any() else "OBE" for s, e in zip(starts, ends, strict=True)}


def timeline_runs(grid: pd.DataFrame, limit: int = 4) -> list[tuple[str, str, str, str]]:
    """Runs to draw, as (model, track, condition, direction): the non-nominal runs with the most misbehaviours,
    one per condition, plus one nominal run."""
    if grid.empty:
        return []
    unexpected = grid[grid["condition"] != "nominal"].sort_values("misbehaviours", ascending=False)
    picked = unexpected.drop_duplicates("condition").head(limit - 1)
    nominal = grid[grid["condition"] == "nominal"].head(1)
    chosen = pd.concat([picked, nominal])
    return list(chosen[["model", "track", "condition", "direction"]].itertuples(index=False, name=None))


def compute_results(store: ResultsStore, out: Path, monitors: Mapping[str, MonitorInfo], labelling: Labelling, *,
                    models: Sequence[str], seed: int, grid: pd.DataFrame,
                    config: Mapping[str, Any] | None = None,
                    curve_thetas: Mapping[str, Mapping[float, float]] | None = None,
                    takeover_s: float = TAKEOVER_S, fresh_tracks: Sequence[str] = (),
                    workers: int = 1) -> dict[str, Any]:
    """Evaluate every monitor, write the CSVs (scores/<kind>.csv, report/*.csv) and store the results.

    `curve_thetas` (kind -> {epsilon: theta}, the epsilons of the safety-cost curve) adds the estimated curve of
    handing over after `takeover_s` (`selforacle.evaluation.safety_cost`, report/safety_cost.csv), over every run
    as the closed loop drives them, fresh roads included. The runs of `fresh_tracks` are evaluated apart
    (`fresh_results`, report/fresh_*.csv); everything else reads the other runs.

    `workers` processes share the independent pieces (`selforacle.evaluation.parallel`; the same values with any
    number). Returns the stored results (what `ResultsStore.results` gives back).
    """
    with job_mapper(workers) as mapper:
        return _compute_results(store, Path(out), monitors, labelling, models=models, seed=seed, grid=grid,
                                config=config, curve_thetas=curve_thetas, takeover_s=takeover_s,
                                fresh_tracks=fresh_tracks, mapper=mapper)


def _compute_results(store: ResultsStore, out: Path, monitors: Mapping[str, MonitorInfo], labelling: Labelling, *,
                     models: Sequence[str], seed: int, grid: pd.DataFrame, config: Mapping[str, Any] | None,
                     curve_thetas: Mapping[str, Mapping[float, float]] | None, takeover_s: float,
                     fresh_tracks: Sequence[str], mapper: Mapper) -> dict[str, Any]:
    report_dir = out / "report"
    trained = None
    if fresh_tracks:
        trained = sorted(set(store.settings()["track"].astype(str)) - set(fresh_tracks))
    ev = Evaluation(store, monitors, labelling, models=models, seed=seed, tracks=trained, mapper=mapper)
    for kind, df in ev.scores.items():
        atomic_write_csv(out / "scores" / f"{kind}.csv", df[["run", "frame", "misbehaviour", "loss"]])
    rows = ev.table_rows()
    tables = {"table1": pd.DataFrame(rows), "rq2": ev.rq2(), "k_sweep": ev.k_sweep(),
              "per_condition": ev.per_condition(), "obe_vs_crash": ev.obe_vs_crash()}
    points, chance = ev.curve_points()
    for name, table in tables.items():
        atomic_write_csv(report_dir / f"{name}.csv", table)
    atomic_write_csv(report_dir / "curves.csv", points)
    safety = same_runs = split = pd.DataFrame()
    driven = closed_loop_rows(store)
    if curve_thetas:
        from selforacle.evaluation.estimate_split import estimate_split
        from selforacle.evaluation.safety_cost import estimate_curve, estimate_on_driven_runs, study_truth

        curve_monitors = {k: (monitors[k].name, monitors[k].filter_k, t) for k, t in curve_thetas.items()
                          if k in monitors}
        truth = study_truth(store)
        setup = {"healing_frames": labelling.healing, "window": labelling.window, "reaction": labelling.reaction,
                 "takeover_s": takeover_s}
        # over every run, fresh roads included: the closed loop drives them all, so estimate and driven compare
        # like for like
        every = ev if trained is None else Evaluation(store, monitors, labelling, models=models, seed=seed,
                                                      mapper=mapper, scores=ev.all_scores)
        safety = estimate_curve(every.scores, curve_monitors, truth, **setup)
        atomic_write_csv(report_dir / "safety_cost.csv", safety)
        if not driven.empty:
            settings = store.settings()
            run_models = dict(zip(settings["id"].astype(int), settings["model"].astype(str), strict=True))
            same_runs = estimate_on_driven_runs(every.scores, curve_monitors, truth, run_models, driven, **setup)
            ids = {(m, t, c, d): int(i) for i, m, t, c, d in
                   settings[["id", "model", "track", "condition", "run"]].itertuples(index=False)}
            split = estimate_split(every.scores, curve_monitors, truth, driven, ids, **setup)
            atomic_write_csv(report_dir / "estimate_split.csv", split)
    timelines = []
    for model, track, condition, direction in timeline_runs(grid):
        sid = store.setting_id(model, track, condition, direction)
        if sid is not None:
            timelines.append({"run": f"{model}-{track}-{condition}", "setting_id": sid})
    results = {
        "config": dict(config or {}), "labelling": asdict(labelling), "fps": ev.fps,
        "models": list(models), "monitors": [m.to_dict() for m in monitors.values()],
        "rows": rows, "rq2": _records(tables["rq2"]), "k_sweep": _records(tables["k_sweep"]),
        "per_condition": _records(tables["per_condition"]), "obe_vs_crash": _records(tables["obe_vs_crash"]),
        "left_out": list(ev.left_out.items()), "chance": chance, "timelines": timelines, "grid": _records(grid),
        "closed_loop": closed_loop_tables(driven),
        "safety_cost": _records(safety), "safety_cost_driven_runs": _records(same_runs), "takeover_s": takeover_s,
        "estimate_split": _records(split),
    }
    if fresh_tracks:
        results["fresh"] = fresh_results(store, out, monitors, labelling, models=models, seed=seed,
                                         tracks=fresh_tracks, mapper=mapper, scores=ev.all_scores)
    store.put_results(results)
    return store.results()


def fresh_results(store: ResultsStore, out: Path, monitors: Mapping[str, MonitorInfo], labelling: Labelling,
                  *, models: Sequence[str], seed: int, tracks: Sequence[str], mapper: Mapper = serial,
                  scores: Mapping[str, pd.DataFrame] | None = None) -> dict[str, Any]:
    """The fresh roads' results with the thresholds and filter k fitted on the training tracks: Table 1's rows,
    per condition, and each nominal run's per-frame alarm rate at each epsilon (report/fresh_*.csv; the values
    in scores/fresh/<kind>.csv)."""
    report_dir = Path(out) / "report"
    ev = Evaluation(store, monitors, labelling, models=models, seed=seed, tracks=tracks, store_prefix="fresh/",
                    mapper=mapper, scores=scores)
    for kind, df in ev.scores.items():
        atomic_write_csv(Path(out) / "scores" / "fresh" / f"{kind}.csv", df[["run", "frame", "misbehaviour", "loss"]])
    rows = ev.table_rows()
    per_condition, nominal_runs = ev.per_condition(), nominal_run_alarm_rates(ev)
    curve = learning_curve_rows(ev)
    if len(curve):
        atomic_write_csv(report_dir / "fresh_learning_curve.csv", curve)
    for name, table in (("table1", pd.DataFrame(rows)), ("per_condition", per_condition),
                        ("nominal_runs", nominal_runs)):
        atomic_write_csv(report_dir / f"fresh_{name}.csv", table)
    return {"tracks": list(tracks), "rows": rows, "per_condition": _records(per_condition),
            "nominal_runs": _records(nominal_runs), "learning_curve": _records(curve)}


#: The store's step naming the learning curve's sizes (`selforacle.study.learning_curve`).
LEARNING_CURVE_KEY = "report/learning-curve"


def learning_curve_rows(ev: Evaluation) -> pd.DataFrame:
    """The forecaster's strict AUC-PRC and AUC-ROC on the fresh roads' weather and light runs against the number of
    training tracks it learnt from, with run- and road-level 95% intervals; every point with the filter k of the
    study's forecaster. Empty without a learning curve in the store."""
    info, forecaster = ev.store.step_info(LEARNING_CURVE_KEY), ev.monitors.get("forecaster")
    columns = ["training_tracks", "monitor", "auc_prc", "auc_prc_lo", "auc_prc_hi", "auc_prc_road_lo",
               "auc_prc_road_hi", "auc_roc", "anomalous_windows", "windows", "roads"]
    if not info or forecaster is None:
        return pd.DataFrame(columns=columns)
    sizes, total, rows = [int(n) for n in info["sizes"]], len(info["tracks"]), []
    meta = ev.store.settings().rename(columns={"id": "setting_id"})[["setting_id", "model", "track", "condition"]]
    fresh = set(ev.scores["forecaster"]["setting_id"]) if "forecaster" in ev.scores else set()
    for n in sizes:
        name = "FORECASTER" if n >= total else f"FORECASTER@{n}"
        scores = ev.store.scores(name).merge(meta, on="setting_id", how="inner")
        scores = scores[scores["setting_id"].isin(fresh)]
        unexpected = scores[(scores["condition"] != "nominal") & ~scores["condition"].isin(STRESSORS)]
        windows = ev.labelled(unexpected, ev.params("forecaster"))
        if windows is None or not len(windows):
            continue
        cells = protocol_cells(windows, None, {EPSILONS[0]: forecaster.threshold(EPSILONS[0])}, seed=ev.seed,
                               tracks=run_tracks(unexpected))
        rows.append({"training_tracks": n, "monitor": name, **{k: cells.get(f"strict/{k}") for k in columns[2:8]},
                     "anomalous_windows": int((windows["kind"] == ANOMALOUS).sum()), "windows": len(windows),
                     "roads": cells.get("strict/roads")})
    return pd.DataFrame(rows, columns=columns)


def nominal_run_alarm_rates(ev: Evaluation) -> pd.DataFrame:
    """One row per monitor and nominal run: the share of its frames that alarm at each epsilon's threshold."""
    rows = []
    for kind, monitor in ev.monitors.items():
        nominal = ev.subset(kind, model=None, nominal=True)
        k = int(monitor.filter_k)
        for run, part in nominal.groupby("run", sort=True):
            rows.append({"monitor": ev.names[kind], "run": run, "track": str(part["track"].iloc[0]),
                         **{f"frame_alarm_rate@{eps}": frame_alarm_rate(part, monitor.threshold(eps), filter_k=k)
                            for eps in EPSILONS}})
    return pd.DataFrame(rows, columns=["monitor", "run", "track", *(f"frame_alarm_rate@{e}" for e in EPSILONS)])
