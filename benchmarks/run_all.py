"""Run every benchmark module, one after the other: `make bench` (full) or `make bench ARGS=--quick`.

    .venv/bin/python -m benchmarks.run_all [--quick] [--only sim,sdc] [--results DIR]

Full runs rewrite benchmarks/results-*.md (some scripts only print their table). `--quick` runs each
benchmark with small arguments (a smoke test of every script, a few minutes on 2 cores) and writes its results
under a scratch folder (or --results DIR) so the recorded figures stay as they are. Benchmarks whose optional
dependency is missing (ray, the [udacity] extra) are skipped with a line saying so. The scripts that need a
study folder or a real Udacity recording are not run here: `ANALYSES` lists them (their docstrings say how to
run them). Every script in benchmarks/ is in one of the two lists (tests/test_tree_hygiene.py checks it);
settled experiments leave benchmarks/ for docs/experiments.md.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import RESULTS_ENV

ROOT = Path(__file__).resolve().parent.parent

#: name -> (module, full arguments, quick arguments (None: no quick mode), an import it needs or None)
BENCHMARKS: dict[str, tuple[str, list[str], list[str] | None, str | None]] = {
    "sim": ("benchmarks.bench_sim", [], ["--frames", "20", "--repeats", "1", "--tracks", "lake",
                                         "--conditions", "nominal"], None),
    "sdc": ("benchmarks.bench_sdc", [], ["--frames", "20"], None),
    "monitors": ("benchmarks.bench_monitors", [], ["--frames", "120", "--epochs", "1"], None),
    "evaluation": ("benchmarks.bench_evaluation", [], ["--runs", "4", "--frames", "300"], None),
    "export": ("benchmarks.bench_export", [], ["--frames", "30"], "onnxruntime"),
    # its SAE/VAE reference rows train on 1,000 frames with default epochs: tens of minutes, no quick mode
    "deeproad": ("benchmarks.bench_deeproad", [], None, None),
    "bridge": ("benchmarks.bench_bridge", [], ["--frames", "30", "--warmup", "5", "--malformed", "50",
                                               "--repeats", "1"], "socketio"),
    "ray": ("benchmarks.bench_ray", [], ["--conditions", "nominal", "--seconds", "3"], "ray"),
    "agent-runtime": ("benchmarks.bench_agent_runtime", [],
                      ["--frames", "8", "--warmup", "2", "--rounds", "2"], "onnxruntime"),
    "protocols": ("benchmarks.bench_protocols", [],
                  ["--windows", "1000", "--runs", "12", "--resamples", "20"], None),
    "bridge-flood": ("benchmarks.bridge_flood", [], [], None),
    # trains three monitors and drives four labelled runs first: tens of minutes, no quick mode
    "online-offline": ("benchmarks.bench_online_offline", [], None, None),
    "batch-invariance": ("benchmarks.bench_batch_invariance", [], ["--frames", "16", "--batches", "4"], None),
    "whitebox": ("benchmarks.bench_whitebox", [],
                 ["--frames", "8", "--online", "1", "--models", "dave2", "--kinds", "mcdropout"], None),
    # a study subset at the baseline commit and at HEAD, one after the other: tens of minutes, no quick mode
    "study-speed": ("benchmarks.bench_study", [], None, None),
    # the evaluation and report step of a complete-size synthetic folder at the baseline commit and at HEAD
    "report-step": ("benchmarks.bench_report_step", ["--baseline", "6a525d9"], ["--frames", "300"], None),
}

#: Scripts run by hand, not by this runner: name -> what it is for. Each needs a study folder, a real
#: recording or hours of training; its docstring gives the command.
ANALYSES: dict[str, str] = {
    "stressor_study": "a finished study's stressor runs: misbehaviours, the monitors' AUCs "
                      "(results-stressors.md)",
    "forecaster_study": "the forecaster cross-fitted on a finished study, strict protocol "
                        "(results-forecaster*.md)",
    "bench_safety_cost": "a finished study's estimated safety-cost curve of handing over "
                         "(results-safety-cost-*.md)",
    "closed_loop_estimate": "where a finished study's estimated safety gain of handing over parts from the "
                            "driven one (results-closed-loop-estimate.md)",
    "bench_scoring_runtime": "a study's monitors scored on torch and on onnxruntime "
                             "(results-scoring-runtime.md)",
    "lake_validation": "the monitors on a real Udacity recording, held-out frames "
                       "(results-lake-validation.md)",
    "corruption_validation": "the monitors against the ImageNet-C corruptions on a real recording "
                             "(results-corruptions.md; the [bench] extra)",
    "train_default_models": "the one command that makes the shipped driving-model weights "
                            "(src/selforacle/weights)",
    "profile_study_run": "where a grid run's and a closed-loop run's time goes per frame, by stage "
                         "(results-profile.md)",
    "study_time": "a finished study's wall time, peak memory, steps and cost per monitor from its GNU time log "
                  "(results-paper-study.md: the paper's six monitors from scratch)",
    "bench_fresh_roads": "the driving models' nominal laps on fresh roads and the named tracks, and the "
                         "expert's laps on the road family (results-fresh-roads.md; tens of minutes)",
    "closed_loop_split": "a finished study's driven points split by training tracks, fresh roads and model "
                         "(results-closed-loop-*.md)",
    "bench_worker_memory": "one process's resident memory while it drives rendered runs track after track "
                           "(results-worker-memory.md; minutes)",
    "bench_training_memory": "peak memory of decoding a study's training frames and fitting a monitor on them "
                             "(results-training-memory.md)",
}

#: Modules of benchmarks/ that are not scripts: name -> what it is.
HELPERS: dict[str, str] = {
    "__init__": "the package",
    "common": "the helpers the scripts share (machine line, results files)",
    "run_all": "this runner",
    "frame_cost": "one checkout's CPU per frame, which bench_study runs at the baseline and at HEAD",
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small arguments; results to a scratch folder")
    parser.add_argument("--only", default="", help=f"comma-separated subset of {','.join(BENCHMARKS)}")
    parser.add_argument("--results", type=Path, default=None, help="folder for results-*.md (default: "
                        "benchmarks/ for full runs, a temporary folder for --quick)")
    args = parser.parse_args(argv)
    names = [n for n in args.only.split(",") if n] or list(BENCHMARKS)
    unknown = sorted(set(names) - set(BENCHMARKS))
    if unknown:
        parser.error(f"unknown benchmark(s) {', '.join(unknown)}; choose from {', '.join(BENCHMARKS)}")
    scratch = tempfile.TemporaryDirectory(prefix="selforacle-bench-") if args.quick and args.results is None else None
    env = dict(os.environ)
    results = args.results or (Path(scratch.name) if scratch else None)
    if results is not None:
        results.mkdir(parents=True, exist_ok=True)
        env[RESULTS_ENV] = str(results)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    failed = []
    try:
        for name in names:
            module, full, quick, needs = BENCHMARKS[name]
            if args.quick and quick is None:
                print(f"[{name}] skipped: no quick mode (run it without --quick)", flush=True)
                continue
            if needs and importlib.util.find_spec(needs) is None:
                print(f"[{name}] skipped: {needs} is not installed", flush=True)
                continue
            cmd = [sys.executable, "-m", module, *(quick if args.quick and quick is not None else full)]
            print(f"[{name}] {' '.join(cmd[1:])}", flush=True)
            start = time.perf_counter()
            rc = subprocess.run(cmd, cwd=ROOT, env=env).returncode
            print(f"[{name}] exit {rc} after {time.perf_counter() - start:.0f} s", flush=True)
            if rc:
                failed.append(name)
    finally:
        if scratch is not None:
            scratch.cleanup()
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
