"""The estimated safety-cost curve of a finished study folder, read only: what handing over on each alarm buys.

For every monitor of the study at epsilon 0.2, 0.1, 0.05, 0.01 and 0.001, and for the foresight and condition
oracles: the share of the unexpected-condition misbehaviours prevented, the share of unexpected-condition driving
handed over to the fallback, false handovers per 10 minutes of nominal driving and the median lead time, estimated
from the stored open-loop scores (`selforacle.evaluation.safety_cost`). The study's results.sqlite is copied to a
scratch folder first and its monitor files are only read, so the study folder is not written. Driven handover
points already in the study are set beside the estimate.

Run: PYTHONPATH=src python -m benchmarks.bench_safety_cost --study DIR [--takeover-s 1.5] [--name safety-cost]
Writes benchmarks/results-<name>.md and results-<name>.png (+ .svg).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

from benchmarks.common import results_path, write_results


def study_config(store, out: Path):
    """The study's `StudyConfig` from its stored results, pointed at `out`."""
    from selforacle.study.config import StudyConfig

    stored = (store.results() or {}).get("config") or {}
    fields = {f.name for f in dataclasses.fields(StudyConfig)}
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in stored.items() if k in fields and k != "out"}
    return StudyConfig(out=out, **values)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", required=True, type=Path)
    parser.add_argument("--takeover-s", type=float, default=1.5)
    parser.add_argument("--name", default="safety-cost")
    args = parser.parse_args()

    from selforacle.evaluation.closed_loop_results import closed_loop_tables, results
    from selforacle.evaluation.safety_cost import CURVE_EPSILONS, estimate_curve, study_truth
    from selforacle.evaluation.store import ResultsStore
    from selforacle.evaluation.study_results import monitor_info
    from selforacle.report.closed_loop import beats_sentence, driven_handover
    from selforacle.report.plots import safety_cost_plot
    from selforacle.study.orchestrator import study_monitors
    from selforacle.version import __version__

    started = time.perf_counter()
    study = args.study.resolve()
    scratch = Path(tempfile.mkdtemp(prefix="safety-cost-"))
    for suffix in ("", "-wal", "-shm"):
        src = study / f"results.sqlite{suffix}"
        if src.is_file():
            shutil.copy2(src, scratch / src.name)
    (scratch / "monitors").symlink_to(study / "monitors", target_is_directory=True)
    with ResultsStore(scratch / "results.sqlite") as store:
        cfg = study_config(store, scratch)
        monitors = study_monitors(cfg)
        infos = {kind: monitor_info(kind, m, CURVE_EPSILONS) for kind, m in monitors.items()}
        scores = {kind: store.scores(info.name) for kind, info in infos.items()}
        truth = study_truth(store)
        curve = estimate_curve(scores, {k: (i.name, i.filter_k, i.thetas) for k, i in infos.items()}, truth,
                               healing_frames=cfg.healing, window=cfg.window, reaction=cfg.reaction,
                               takeover_s=args.takeover_s)
        driven = driven_handover(closed_loop_tables(results(store)))
    shutil.rmtree(scratch, ignore_errors=True)
    elapsed = time.perf_counter() - started

    figure = safety_cost_plot(curve, driven, results_path(args.name).with_suffix(".png"))
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            check=False).stdout.strip() or "unknown"

    def pct(v: float) -> str:
        return "n.a." if not math.isfinite(v) else f"{100 * v:.1f}%"

    def num(v: float, d: int = 2) -> str:
        return "n.a." if not math.isfinite(v) else f"{v:.{d}f}"

    runs = len(truth)
    unexpected = sum(1 for t in truth.values() if t.condition != "nominal")
    lines = [f"selforacle {__version__}, commit {commit}; study {study} ({runs} runs, {unexpected} under "
             f"unexpected conditions, {sum(len(t.misbehaviour) for t in truth.values())} frames); takeover "
             f"{args.takeover_s:g} s, healing period {cfg.healing} frames; estimated in {elapsed:.0f} s.", "",
             "Estimated from the open-loop scores: a misbehaviour counts as prevented when a handover episode began "
             f"at least {args.takeover_s:g} s before it and lasted until it (`selforacle.evaluation.safety_cost`).",
             "", "| monitor | epsilon | misbehaviours | prevented | handed over | false handovers per 10 min "
             "| median lead [s] |", "|---|---|---|---|---|---|---|"]
    for r in curve.itertuples(index=False):
        eps = "reference" if not math.isfinite(r.epsilon) else f"{r.epsilon:g}"
        lines.append(f"| {r.monitor} | {eps} | {r.misbehaviours} | {pct(r.prevented)} | {pct(r.handover_share)} | "
                     f"{num(r.false_per_10min)} | {num(r.median_lead_s, 1)} |")
    if len(driven):
        lines += ["", "Driven closed-loop handover points of the study (`selforacle study --healing handover`):", "",
                  "| monitor | epsilon | prevented | handed over | false handovers per 10 min | median lead [s] |",
                  "|---|---|---|---|---|---|"]
        for r in driven.itertuples(index=False):
            lines.append(f"| {r.monitor} | {r.epsilon:g} | {pct(r.prevented)} | {pct(r.handover_share)} | "
                         f"{num(r.false_per_10min)} | {num(r.median_lead_s, 1)} |")
    lines += ["", f"![prevented vs handed over]({figure})", "", beats_sentence(curve)]
    body = "\n".join(lines)
    print(body)
    path = write_results(args.name, "Safety-cost curve of handing over, estimated from a study's open-loop scores",
                         f"PYTHONPATH=src python -m benchmarks.bench_safety_cost --study {args.study} --takeover-s "
                         f"{args.takeover_s:g} --name {args.name}", body)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
