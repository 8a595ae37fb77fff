"""The forecaster measured on a finished study folder, read only: cross-fitted per driving model, strict protocol.

    PYTHONPATH=src .venv/bin/python -m benchmarks.forecaster_study --study DIR [--cache DIR] [--inputs a,b]

Leave one track out (each model's runs of two tracks train the forecaster, their nominal runs give its threshold,
the third track's runs are scored) and leave one condition out. Reports total, per model and per condition strict
AUC-PRC / AUC-ROC with 95% bootstrap intervals (runs resampled), labelled, scored and resampled by the study's
own evaluation (`label_windows`, `auc_intervals`: one figure for the same values), the nominal per-frame alarm
rate at epsilon 0.05 on the held-out tracks' nominal runs, both learners (boosting, late fusion), the ablation (image, telemetry,
monitor values, all) and the privileged ceiling (the same learner also given intensity and cte: an upper
reference, not a result), beside COMBO's stored values on the same windows. Writes
benchmarks/results-forecaster.md and the folds' provenance (benchmarks/results-forecaster-provenance.json).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from benchmarks.common import results_path, write_results  # noqa: E402
from selforacle.errors import DataError  # noqa: E402
from selforacle.evaluation.labelling import label_windows  # noqa: E402
from selforacle.evaluation.metrics import auc_arrays  # noqa: E402
from selforacle.evaluation.protocol_tables import auc_intervals, road_auc_intervals  # noqa: E402
from selforacle.evaluation.store import ResultsStore  # noqa: E402
from selforacle.fileio import atomic_write_text  # noqa: E402
from selforacle.filters import causal_mean  # noqa: E402
from selforacle.labels import ANOMALOUS  # noqa: E402
from selforacle.monitors.forecaster import (  # noqa: E402
    NOMINAL,
    Forecaster,
    StudyData,
    StudyRun,
    base_names,
    cross_fit,
    feature_names,
    folds,
    provenance,
    study_runs,
)

#: The study's strict protocol: every window of the unexpected-condition runs.
PROTOCOL = "strict"
LABELLING = {"window": 30, "reaction": 50, "healing": 60}
CEILING = "PRIVILEGED CEILING (given intensity and cte; upper reference, not a result)"


def finished_runs(study: Path) -> list[StudyRun]:
    """The grid recordings of a study whose run.json is written (finished), read from the folders."""
    runs = []
    for i, marker in enumerate(sorted((study / "grid" / "recordings").glob("*/run.json"))):
        meta = json.loads(marker.read_text())
        runs.append(StudyRun(marker.parent.name, -1 - i, str(meta["model"]), str(meta["track"]),
                             str(meta["condition"]), str(marker.parent)))
    tracks = {m: {r.track for r in runs if r.model == m} for m in {r.model for r in runs}}
    runs = [r for r in runs if len(tracks[r.model]) >= 2]  # leaving a track out needs two
    if not runs:
        raise DataError(f"{study}: no driving model with finished recordings on two tracks")
    return runs


class Ceiling(Forecaster):
    """The same learner with the privileged intensity and cte appended as inputs (benchmark only: a reference)."""

    def _check_params(self) -> None:
        inputs = self.inputs
        self.inputs = tuple(n for n in inputs if n not in ("intensity", "cte"))
        try:
            super()._check_params()
        finally:
            self.inputs = inputs

    @property
    def feature_names_(self) -> list[str]:
        return feature_names(base_names(self.inputs, self.uses_route))


def with_privileged(data: StudyData) -> StudyData:
    """A view of `data` whose base rows end with the run's intensity and cte columns."""
    class View(StudyData):
        def __getitem__(self, name: str):
            d = data[name]
            from selforacle.monitors.forecaster import RunData

            extra = [np.nan_to_num(d.extra.get(k, np.zeros(len(d))))[:, None] for k in ("intensity", "cte")]
            return RunData(d.name, np.column_stack([d.base, *extra]), d.misbehaviour, d.condition, d.track, d.model,
                           d.extra)

    view = View(data.store, list(data.runs.values()), data.inputs, None)
    return view


def windows_of(scores: dict[str, np.ndarray], data: StudyData, k_of: dict[str, int]) -> pd.DataFrame:
    """Strict windows of every scored run, labelled and scored as the study's evaluation does
    (`selforacle.evaluation.labelling.label_windows`: the causal mean begun again at each restart), with the run's
    model, condition and track."""
    parts = []
    for name, s in scores.items():
        run = data.runs[name]
        w = label_windows(data[name].misbehaviour, s, run=name, filter_k=k_of[name], **LABELLING)
        parts.append(w.assign(model=run.model, condition=run.condition, track=run.track))
    return pd.concat(parts, ignore_index=True)


def aucs(w: pd.DataFrame, seed: int = 0) -> dict[str, Any]:
    """Strict AUC-PRC and AUC-ROC of windows with the study's 95% intervals (`protocol_tables`): resampling runs
    and resampling tracks; chance = the anomalous share."""
    anomalous = (w["kind"] == ANOMALOUS).to_numpy()
    roc, prc = auc_arrays(anomalous, w["score"].to_numpy())
    runs = auc_intervals(PROTOCOL, w, seed=seed) if roc is not None else {}
    tracks = dict(zip(w["run"], w["track"], strict=True))
    roads = road_auc_intervals(PROTOCOL, w, tracks, seed=seed) if roc is not None else {}
    return {"prc": prc, "roc": roc, "prc_ci": runs.get("auc_prc"), "roc_ci": runs.get("auc_roc"),
            "prc_road_ci": roads.get("auc_prc"), "windows": len(w), "anomalous": int(anomalous.sum())}


def fmt(v: float | None, ci: tuple[float, float] | None = None) -> str:
    if v is None:
        return "n/a"
    return f"{v:.3f}" + (f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else "")


def alarm_counts(values: np.ndarray, k: int, theta: float) -> tuple[int, int]:
    """(frames alarmed, frames defined) of one run's values under the causal mean of k and threshold theta."""
    f = causal_mean(values, k)
    ok = np.isfinite(f)
    return int((f[ok] >= theta).sum()), int(ok.sum())


def nominal_alarm_rate(cf, data: StudyData) -> float | None:
    """Per-frame alarm rate at epsilon 0.05 on the scored nominal runs (each with its fold's theta and k)."""
    alarmed = defined = 0
    for name, s in cf.scores.items():
        if data.runs[name].condition != NOMINAL:
            continue
        fold = cf.fold_of[name]
        a, d = alarm_counts(s, fold.info["filter_k"], fold.info["theta@0.05"])
        alarmed, defined = alarmed + a, defined + d
    return alarmed / defined if defined else None


def rate(values: np.ndarray, k: int, theta: float) -> float:
    alarmed, defined = alarm_counts(values, k, theta)
    return alarmed / defined


def alarm_rates_by_fold(cf, data: StudyData) -> str:
    """Per fold: the nominal per-frame alarm rate at epsilon 0.05 on the held-out track's nominal run and on the
    fold's own calibration runs, under the fold's threshold method and under the pooled conformal threshold."""
    lines = ["| fold | method | theta@0.05 | calibration runs' rates | held-out nominal rate |", "|---|---|---|---|---|"]
    for fold in {f.name: f for f in cf.fold_of.values()}.values():
        forecaster = cf.forecasters[fold.name]
        k = fold.info["filter_k"]
        held = [n for n in fold.test if data.runs[n].condition == NOMINAL]
        # the values its threshold was fitted on, one array per calibration run
        groups = forecaster.calibration_groups_
        cal = [forecaster.calibration_errors_[groups == g] for g in np.unique(groups)]
        methods = dict.fromkeys((forecaster.threshold_method_, "conformal"))
        for method in methods:
            theta = float(forecaster.with_filter("mean", threshold_method=method).threshold(0.05))
            own = ", ".join(f"{rate(v, k, theta):.3f}" for v in cal)
            out = ", ".join(f"{rate(cf.scores[n], k, theta):.3f}" for n in held)
            lines.append(f"| {fold.name} | {method} | {theta:.4f} | {own} | {out or 'n/a'} |")
    return "\n".join(lines)


def evaluate(label: str, cf, data: StudyData, *, unexpected_only: bool = True) -> dict[str, Any]:
    k_of = {n: f.info["filter_k"] for n, f in cf.fold_of.items()}
    scores = {n: s for n, s in cf.scores.items() if data.runs[n].condition != NOMINAL or not unexpected_only}
    w = windows_of(scores, data, k_of)
    return {"label": label, "windows": w, "total": aucs(w), "fit_seconds": cf.fit_seconds,
            "alarm_rate": nominal_alarm_rate(cf, data), "crossfit": cf}


def online_timing(cf, data: StudyData, frames: int = 600) -> str:
    """Per-frame cost of the online oracle with one fitted forecaster (one thread), on the first `frames` frames
    of a held-out unexpected-condition run it scored offline; the largest online-offline difference too."""
    import torch

    from selforacle.data.recordings import load_frames, read_recording
    from selforacle.oracle import OnlineOracle

    torch.set_num_threads(1)
    name = next(n for n in cf.scores if data.runs[n].condition != NOMINAL)
    forecaster = cf.forecasters[cf.fold_of[name].name]
    if forecaster.inputs:
        return "## Online\n\nThe default reads other monitors' values: timed with them in the study only."
    if forecaster.uses_route:
        from selforacle.monitors.forecaster import run_meta

        direction = run_meta(Path(data.runs[name].recording)).get("direction") or "normal"
        forecaster.set_route(f"{data.runs[name].track}:{direction}")
    rec = read_recording(data.runs[name].recording)
    n = min(frames, len(rec))
    images, _, _ = load_frames(rec, rows=range(n))
    log = rec.log
    oracle = OnlineOracle(forecaster, 0.05)
    losses, times = [], []
    for t in range(n):
        tel = {"speed": float(log["speed"].iloc[t]),
               **{c: float(log[c].iloc[t - 1]) if t else 0.0 for c in ("steering", "throttle", "brake")}}
        started = time.perf_counter()
        step = oracle.step(images[t], tel)
        times.append(time.perf_counter() - started)
        losses.append(step.loss)
    diff = float(np.max(np.abs(np.asarray(losses, dtype=float) - cf.scores[name][:n])))
    ms = np.asarray(times) * 1000
    return (f"## Online (one thread)\n\n`OnlineOracle.step` with {cf.fold_of[name].name} on the first {n} frames of "
            f"{name}: median {np.median(ms):.2f} ms, 95th percentile {np.percentile(ms, 95):.2f} ms, max "
            f"{ms.max():.2f} ms per frame (frame statistics, telemetry, {len(forecaster.feature_names_)} features, "
            f"trees); largest |online - offline| forecast: {diff:.1e}.")


def stored_windows(store: ResultsStore, monitor: str, data: StudyData, names: list[str]) -> pd.DataFrame | None:
    """A stored monitor's strict windows over the same runs (its stored values, filter 1)."""
    if monitor not in store.scored_monitors():
        return None
    scores = {}
    for name in names:
        df = store.scores(monitor, [data.runs[name].setting_id]).sort_values("frame")
        scores[name] = df["loss"].to_numpy(dtype=np.float64)
    return windows_of(scores, data, dict.fromkeys(names, 1))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--study", type=Path, required=True)
    p.add_argument("--cache", type=Path, default=None, help="where the runs' features are kept (outside the study)")
    p.add_argument("--inputs", default="lstm-trend,mcdropout-trend",
                   help="monitors whose stored values the 'scores' rows read, by their stored names (those the study "
                        "has)")
    p.add_argument("--learner", default="hgb", choices=["hgb", "fusion"], help="the learner of the ablation rows")
    p.add_argument("--route", action="store_true",
                   help="every forecaster also reads the route map (source 'route'); the ablation gets a route row")
    p.add_argument("--name", default="forecaster")
    p.add_argument("--baselines", default="COMBO,LSTM-TREND,MCDROPOUT-TREND,SAE",
                   help="stored monitors shown on the same windows (those the study has)")
    args = p.parse_args(argv)
    study = args.study.resolve()
    if args.cache and study in args.cache.resolve().parents:
        raise SystemExit("--cache must lie outside the study folder")
    store = ResultsStore(study / "results.sqlite", read_only=True)
    try:
        runs = study_runs(store, study)
    except DataError:  # a study still simulating: its finished recordings, no stored monitor values
        runs = finished_runs(study)
        print(f"no stored settings yet: {len(runs)} finished recordings", flush=True)
    stored = store.scored_monitors()
    inputs = tuple(n for n in args.inputs.split(",") if n)
    unknown = [n for n in inputs if n.upper() not in stored]
    if unknown:
        raise SystemExit(f"--inputs {','.join(unknown)}: no stored values of that name in the study (it has "
                         f"{', '.join(sorted(stored))})")
    plain = StudyData(store, runs, (), args.cache, route=args.route)
    with_inputs = StudyData(store, runs, inputs, args.cache, route=args.route)
    seen = ("image", "telemetry", "route") if args.route else ("image", "telemetry")
    what = "image + telemetry" + (" + route" if args.route else "")
    started = time.perf_counter()
    for r in runs:  # read every run once (decode, statistics) and time it
        plain[r.name]
    read_s = time.perf_counter() - started
    loto = folds(runs, "track")
    loco = folds(runs, "condition")

    def make(learner: str, sources: tuple[str, ...], ins: tuple[str, ...], cls=Forecaster):
        return lambda model: cls(driving_model=model, learner=learner, sources=sources, inputs=ins, **LABELLING)

    results = {}
    timings = {}
    variants = {
        f"hgb, {what}": (plain, make("hgb", seen, ())),
        f"fusion, {what}": (plain, make("fusion", seen, ())),
    }
    if inputs:
        variants[f"hgb, {what} + monitors"] = (with_inputs, make("hgb", (*seen, "scores"), inputs))
        variants[f"fusion, {what} + monitors"] = (with_inputs, make("fusion", (*seen, "scores"), inputs))
    for label, (data, factory) in variants.items():
        t0 = time.perf_counter()
        results[label] = evaluate(label, cross_fit(loto, data, factory), data)
        timings[label] = time.perf_counter() - t0
        print(label, fmt(results[label]["total"]["prc"], results[label]["total"]["prc_ci"]), flush=True)
    ablation = {}
    full_sources = (*seen, "scores") if inputs else seen
    ab_data = with_inputs if inputs else plain
    all_label = f"{args.learner}, {what}" + (" + monitors" if inputs else "")
    for label, sources in (("image only", ("image",)), ("telemetry only", ("telemetry",)),
                           ("route only", ("route",)), ("monitor values only", ("scores",)), ("all", full_sources)):
        if ("scores" in sources and not inputs) or ("route" in sources and not args.route):
            continue
        if label == "all":  # the same fit as the learner's row above
            ablation[label] = results[all_label]
        else:
            # a row without the route reads runs without the route's columns
            rows = ab_data if "route" in sources or not args.route else StudyData(store, runs, inputs, args.cache)
            ablation[label] = evaluate(label, cross_fit(loto, rows, make(args.learner, sources, inputs)), rows)
        print("ablation", label, fmt(ablation[label]["total"]["prc"]), flush=True)
    ceiling_data = with_privileged(ab_data)
    ceiling = evaluate(CEILING, cross_fit(loto, ceiling_data, make(args.learner, (*seen, "scores"),
                                                                   (*inputs, "intensity", "cte"), Ceiling)),
                       ceiling_data)
    default_label = max(results, key=lambda k: results[k]["total"]["prc"] or 0)
    d_data, d_factory = variants[default_label]
    t0 = time.perf_counter()
    loco_cf = cross_fit(loco, d_data, d_factory)
    loco_s = time.perf_counter() - t0
    loco_res = evaluate("leave one condition out", loco_cf, d_data)
    test_names = [n for n in results[default_label]["windows"]["run"].unique()]
    baselines = {b: stored_windows(store, b, plain, test_names) for b in args.baselines.split(",") if b}
    baselines = {b: w for b, w in baselines.items() if w is not None}
    online = online_timing(results[default_label]["crossfit"], plain if "monitors" not in default_label
                           else with_inputs)
    body = report(results, default_label, ablation, ceiling, loco_res, baselines, inputs, read_s, timings, loco_s,
                  runs, study, args)
    body += ("\n\n## Nominal alarm rate per fold (" + default_label + ")\n\nEach fold's threshold at epsilon 0.05 under "
             "its threshold method and under the pooled conformal quantile, the per-frame alarm rate (filtered "
             "values) on its own calibration runs and on the held-out track's nominal run.\n\n"
             + alarm_rates_by_fold(results[default_label]["crossfit"], d_data))
    body += "\n\n" + online
    command = ("PYTHONPATH=src .venv/bin/python -m benchmarks.forecaster_study --study " + str(args.study)
               + (f" --cache {args.cache}" if args.cache else "") + f" --inputs '{args.inputs}'"
               + f" --learner {args.learner}" + (" --route" if args.route else "") + f" --name {args.name}")
    print(body)
    print(f"wrote {write_results(args.name, 'Forecaster: cross-fitted, strict protocol', command, body)}")
    prov = results_path(f"{args.name}-provenance").with_suffix(".json")
    atomic_write_text(prov, json.dumps({"study": str(study), "leave_one_track_out": provenance(loto),
                                        "leave_one_condition_out": provenance(loco)}, indent=1))
    print(f"wrote {prov}")
    return 0


def row(label: str, res: dict[str, Any], extra: str = "") -> str:
    t = res.get("total", res)
    return (f"| {label} | {fmt(t['prc'], t.get('prc_ci'))} | {fmt(t['roc'], t.get('roc_ci'))} | "
            f"{t['anomalous']}/{t['windows']} |{extra}")


def report(results, default_label, ablation, ceiling, loco_res, baselines, inputs, read_s, timings, loco_s, runs,
           study, args) -> str:
    head = "| forecaster | AUC-PRC [95% CI] | AUC-ROC [95% CI] | anomalous/windows | nominal frame alarm rate @0.05 |"
    sep = "|---|---|---|---|---|"
    lines = [f"Study folder `{study}` ({len(runs)} runs; models {', '.join(sorted({r.model for r in runs}))}; "
             f"tracks {', '.join(sorted({r.track for r in runs}))}). Strict protocol over the unexpected-condition "
             f"runs' windows (window {LABELLING['window']}, reaction {LABELLING['reaction']}, healing "
             f"{LABELLING['healing']} frames); 95% percentile bootstrap intervals resampling runs. Input monitors "
             f"(stored values): {', '.join(inputs) or 'none'}.", "",
             "## Leave one track out (per driving model), both learners", "", head, sep]
    for label, res in results.items():
        rate = res["alarm_rate"]
        lines.append(row(label + (" (default)" if label == default_label else ""), res,
                         f" {rate:.4f} |" if rate is not None else " n/a |"))
    lines.append(row(CEILING, ceiling, f" {ceiling['alarm_rate']:.4f} |" if ceiling["alarm_rate"] is not None
                     else " n/a |"))
    for name, bw in baselines.items():
        lines.append(row(f"{name} (unsupervised, its stored values, same windows)", {"total": aucs(bw)}, " |"))
    w = results[default_label]["windows"]
    lines += ["", f"## Per driving model and per condition: {default_label}, leave one track out", "",
              "| scope | AUC-PRC [95% CI] | AUC-ROC [95% CI] | anomalous/windows |", "|---|---|---|---|"]
    for model, part in w.groupby("model"):
        lines.append(row(f"model {model}", {"total": aucs(part)}))
    for cond, part in w.groupby("condition"):
        lines.append(row(f"condition {cond}", {"total": aucs(part)}))
    cw = ceiling["windows"]
    for model, part in cw.groupby("model"):
        lines.append(row(f"model {model}: {CEILING}", {"total": aucs(part)}))
    lines += ["", f"## Leave one condition out (per driving model): {default_label}", "",
              "| scope | AUC-PRC [95% CI] | AUC-ROC [95% CI] | anomalous/windows |", "|---|---|---|---|",
              row("total", loco_res)]
    for cond, part in loco_res["windows"].groupby("condition"):
        lines.append(row(f"condition {cond} (held out)", {"total": aucs(part)}))
    lines += ["", f"## Ablation ({args.learner}, leave one track out)", "",
              "| inputs | AUC-PRC [95% CI] | AUC-ROC [95% CI] | anomalous/windows |", "|---|---|---|---|"]
    for label, res in ablation.items():
        lines.append(row(label, res))
    lines.append(row(CEILING, ceiling))
    lines += ["", "## Cost (this machine, 2 cores shared)", "",
              f"- reading every run once (decode, frame statistics): {read_s:.0f} s"]
    for label, s in timings.items():
        lines.append(f"- leave one track out, {label}: {s:.0f} s (fits {results[label]['fit_seconds']:.0f} s)")
    lines.append(f"- leave one condition out, {default_label}: {loco_s:.0f} s")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
