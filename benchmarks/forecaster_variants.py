"""Changes to the forecaster's training and inputs, measured on a finished study, read only.

    PYTHONPATH=src .venv/bin/python -m benchmarks.forecaster_variants --study DIR --cache DIR [--variants a,b]

Each variant is cross-fitted leaving one track out like benchmarks/forecaster_study.py (the default fusion learner,
image and telemetry inputs) and scored strictly over the unexpected-condition runs' windows, in total and over the
weather conditions only (the stressors left out, as in the study's Table 1):

- `default`: the forecaster from the camera and the telemetry (late fusion, the default without the route);
- `reaction-positive`: the reaction frames between an anomalous window and its misbehaviour also train as positives
  (they are never scored);
- `pooled`: each held-out track's forecaster learns from every driving model's runs of the other tracks (the model
  is not an input);
- `route`, `route-hgb`: the forecaster also reads its route map (source `route`): the road's curvature 0, 20, 40,
  60 and 80 m ahead of the place that its own speed integrates to (`route_map.Route`, `Odometer`), with
  late fusion and with boosting. The camera does not show the road 45-70 m ahead, where the curve lies that a
  misbehaviour 4-7 s later happens in.

Writes benchmarks/results-forecaster-variants.md.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from benchmarks.common import write_results  # noqa: E402
from benchmarks.forecaster_study import LABELLING, ReadOnlyStore, aucs, evaluate, fmt  # noqa: E402
from selforacle.evaluation.labelling import episodes  # noqa: E402
from selforacle.forecaster import Forecaster, RunData  # noqa: E402
from selforacle.sim.conditions import STRESSORS  # noqa: E402
from selforacle.study.forecasting import Fold, StudyData, StudyRun, cross_fit, folds, study_runs  # noqa: E402

VARIANTS: tuple[str, ...] = ("default", "reaction-positive", "pooled", "route", "route-hgb")


class ReactionPositive(Forecaster):
    """The forecaster with the reaction frames before each misbehaviour trained as positives too."""

    def targets(self, run: RunData) -> np.ndarray:
        y = super().targets(run)
        for t in episodes(np.asarray(run.misbehaviour, dtype=bool))[0]:
            y[max(0, t - self.reaction):t] = 1.0
        return y


def pooled_folds(runs: list[StudyRun]) -> list[Fold]:
    """Leave one track out with every model's runs of the other tracks in training (the nominal runs giving the
    threshold and the scored runs stay the model's own)."""
    out = []
    for fold in folds(runs, "track"):
        train = [r.name for r in runs if r.track != fold.held_out and r.condition != "nominal"]
        out.append(Fold(fold.model, fold.scheme, fold.held_out, train, fold.nominal, fold.test))
    return out


def measure(variant: str, runs: list[StudyRun], data: StudyData) -> dict:
    """Cross-fit one variant; its total and weather-only strict AUCs and nominal alarm rate."""
    cls = ReactionPositive if variant == "reaction-positive" else Forecaster
    params = dict(LABELLING)
    if variant.startswith("route"):
        params.update(sources=("image", "telemetry", "route"), learner="hgb" if variant == "route-hgb" else "fusion")
    source = StudyData(data.store, list(data.runs.values()), (), data.cache, route=True) \
        if variant.startswith("route") else data
    fold_list = pooled_folds(runs) if variant == "pooled" else folds(runs, "track")
    for fold in fold_list:
        if {source.runs[n].track for n in (*fold.train, *fold.nominal)} & {source.runs[n].track for n in fold.test}:
            raise SystemExit(f"{fold.name}: a training run shares a track with a scored run")
    started = time.perf_counter()
    res = evaluate(variant, cross_fit(fold_list, source, lambda m: cls(driving_model=m, **params)), source)
    w = res["windows"]
    res["weather"] = aucs(w[~w["condition"].isin(STRESSORS)])
    res["seconds"] = time.perf_counter() - started
    return res


LABELS = {"default": "image + telemetry (fusion; the default without the route)",
          "reaction-positive": "reaction frames trained as positives",
          "pooled": "every driving model's runs in training",
          "route": "with the route map (fusion)", "route-hgb": "with the route map (hgb)"}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--study", type=Path, required=True)
    p.add_argument("--cache", type=Path, default=None, help="where the runs' features are kept (outside the study)")
    p.add_argument("--variants", default=",".join(VARIANTS), help=f"a subset of {','.join(VARIANTS)}")
    args = p.parse_args(argv)
    chosen = [v for v in args.variants.split(",") if v]
    unknown = sorted(set(chosen) - set(VARIANTS))
    if unknown:
        raise SystemExit(f"--variants {','.join(unknown)}: unknown (choose from {','.join(VARIANTS)})")
    study = args.study.resolve()
    if args.cache and study in args.cache.resolve().parents:
        raise SystemExit("--cache must lie outside the study folder")
    store = ReadOnlyStore(study / "results.sqlite")
    runs = study_runs(store, study)
    data = StudyData(store, runs, (), args.cache)
    lines = [f"Study folder `{study}` ({len(runs)} runs). Leave one track out per driving model, strict protocol "
             f"over the unexpected-condition runs' windows (window {LABELLING['window']}, reaction "
             f"{LABELLING['reaction']}, healing {LABELLING['healing']} frames), 95% bootstrap intervals resampling "
             "runs. *Weather*: the windows of the weather conditions only (the stressors left out, as in the "
             "study's Table 1 total).", "",
             "| variant | AUC-PRC [95% CI] | AUC-ROC | weather AUC-PRC [95% CI] | weather AUC-ROC | nominal frame "
             "alarm rate @0.05 | time [s] |", "|---|---|---|---|---|---|---|"]
    for variant in chosen:
        res = measure(variant, runs, data)
        t, wea = res["total"], res["weather"]
        rate = res["alarm_rate"]
        line = (f"| {LABELS[variant]} | {fmt(t['prc'], t['prc_ci'])} | {fmt(t['roc'])} | "
                f"{fmt(wea['prc'], wea['prc_ci'])} | {fmt(wea['roc'])} | "
                f"{'n/a' if rate is None else f'{rate:.4f}'} | {res['seconds']:.0f} |")
        print(line, flush=True)
        lines.append(line)
    command = (f"PYTHONPATH=src .venv/bin/python -m benchmarks.forecaster_variants --study {args.study}"
               + (f" --cache {args.cache}" if args.cache else "") + f" --variants {','.join(chosen)}")
    path = write_results("forecaster-variants", "Forecaster: training variants and the route map", command,
                         "\n".join(lines))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
