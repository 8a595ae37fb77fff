"""Time the study's evaluation and report step on a folder the size of the complete study: 90 runs (3 models x 3
tracks x 8 weather and light conditions and 2 stressors), 16 monitors, the closed loop with handover for 3 monitors
and 2 references on every run.

The folder is synthetic (made by `make_folder`, no simulator or network): the shapes are the complete study's
(about 3,700 frames a run at 12 fps, about 9 misbehaviour episodes per non-nominal run, a fifth of them crashes),
the losses gamma noise with a rise before each episode that differs per monitor. The step timed is the
orchestrator's: `compute_results` with every monitor's curve thresholds, then `render_report` (Markdown and HTML).

Usage: python -m benchmarks.bench_report_step [--baseline COMMIT] [--work DIR] [--runs-per-cell 1] [--frames 3738]
       [--profile FILE]

With --baseline the step runs at that commit (a git worktree) and at this checkout on the same folder, and the
results file gets both times and whether the outputs are equal.
"""

from __future__ import annotations

import argparse
import cProfile
import inspect
import pstats
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

MODELS = ("dave2", "epoch", "chauffeur")
TRACKS = ("lake", "jungle", "mountain")
CONDITIONS = ("nominal", "daynight", "rain", "snow", "fog", "daynight+rain", "daynight+snow", "daynight+fog",
              "speed", "delay")
KINDS = ("sae", "dae", "cae", "vae", "lstm", "deeproad", "sae-gradient", "sae-anisotropy", "mcdropout", "ensemble",
         "attention", "attention-derivative", "mcdropout-trend", "lstm-trend", "combo", "forecaster")
DRIVEN = ("lstm", "sae-gradient", "mcdropout", "foresight", "condition")
FPS = 12.0


def _episodes(rng: np.random.Generator, frames: int, condition: str) -> list[tuple[int, int, bool]]:
    """(first, last, crashed) of a run's misbehaviour episodes: none in nominal runs, about 9 elsewhere."""
    if condition == "nominal":
        return []
    starts = np.sort(rng.choice(np.arange(200, frames - 60), size=int(rng.integers(5, 14)), replace=False))
    return [(int(s), int(s + rng.integers(3, 40)), bool(rng.random() < 0.2)) for s in starts]


def _losses(rng: np.random.Generator, frames: int, episodes: list, lead: int, unscored: int) -> np.ndarray:
    loss = np.convolve(rng.gamma(4.0, 0.05, frames + 9), np.ones(10) / 10, mode="valid")
    for first, _, _ in episodes:
        span = min(first, lead)
        loss[first - span:first] += np.linspace(0.0, 0.4, span) * rng.random()
    loss[:unscored] = np.nan
    return loss


def make_folder(out: Path, *, runs_per_cell: int = 1, frames: int = 3738, seed: int = 0):
    """A study folder with stored runs, scores and closed-loop steps; returns (monitor infos, curve thresholds,
    grid)."""
    from selforacle.evaluation.closed_loop_results import STEP
    from selforacle.evaluation.safety_cost import CURVE_EPSILONS
    from selforacle.evaluation.store import ResultsStore
    from selforacle.evaluation.study_results import EPSILONS, MonitorInfo

    rng = np.random.default_rng(seed)
    leads = {kind: int(rng.integers(5, 120)) for kind in KINDS}
    unscored = {kind: (10 if "lstm" in kind or kind == "forecaster" else 0) for kind in KINDS}
    grid, nominal = [], {kind: [] for kind in KINDS}
    with ResultsStore(out / "results.sqlite") as store:
        for model in MODELS:
            for track in TRACKS:
                for condition in CONDITIONS:
                    for rep in range(runs_per_cell):
                        direction = "normal" if rep == 0 else f"normal-{rep}"
                        episodes = _episodes(rng, frames, condition)
                        m, crashed, obe = (np.zeros(frames, dtype=int) for _ in range(3))
                        for first, last, crash in episodes:
                            m[first:last + 1] = 1
                            (crashed if crash else obe)[first:last + 1] = 1
                        sid = store.put_setting(model, track, condition, direction, fps=FPS, frames=frames)
                        intensity = np.zeros(frames) if condition == "nominal" else np.linspace(0, 1, frames)
                        store.put_frames(sid, np.arange(frames), m, crashed=crashed, obe=obe, intensity=intensity)
                        for kind in KINDS:
                            loss = _losses(rng, frames, episodes, leads[kind], unscored[kind])
                            store.put_distances(sid, kind.upper(), np.arange(frames), loss)
                            if condition == "nominal":
                                nominal[kind].append(loss[np.isfinite(loss)])
                        run = f"{model}-{track}-{condition}" + ("" if rep == 0 else f"-{rep}")
                        grid.append({"model": model, "track": track, "condition": condition,
                                     "direction": direction, "laps": 2, "frames": frames, "seconds": frames / FPS,
                                     "obes": sum(not c for *_, c in episodes),
                                     "crashes": sum(c for *_, c in episodes), "misbehaviours": len(episodes),
                                     "recording": f"recordings/{run}"})
                        for kind in DRIVEN:
                            prevented = int(rng.binomial(len(episodes), 0.9))
                            store.mark_done(f"{STEP}/handover/{kind}/0.05/{run}", action="handover", kind=kind,
                                            monitor=kind.upper(), epsilon=0.05, model=model, track=track,
                                            condition=condition, direction=direction, frames=frames,
                                            obes=len(episodes) - prevented, crashes=0,
                                            open_misbehaviours=len(episodes), healing_frames=60,
                                            episodes=int(rng.integers(0, 12)), distance_m=frames * 1.5,
                                            open_frames=frames, open_distance_m=frames * 1.5, fps=FPS,
                                            fallback_frames=int(rng.integers(0, frames // 4)),
                                            lead_s=list(rng.random(prevented) * 3))
    infos, curve = {}, {}
    for kind in KINDS:
        values = np.concatenate(nominal[kind])
        curve[kind] = {e: float(np.quantile(values, 1 - e)) for e in CURVE_EPSILONS}
        infos[kind] = MonitorInfo(kind, kind.upper(), int(rng.choice([1, 4, 8, 16])),
                                  {e: curve[kind][e] for e in EPSILONS}, "gamma (synthetic)", {})
    return infos, curve, pd.DataFrame(grid)


def evaluate_and_report(out: Path, infos, curve, grid: pd.DataFrame) -> dict[str, float]:
    """The orchestrator's evaluation and report step on OUT; seconds of each half."""
    from selforacle.evaluation.store import ResultsStore
    from selforacle.evaluation.study_results import Labelling, compute_results
    from selforacle.report import render_report

    # the study's default of two worker processes, where the code takes them
    workers = {"workers": 2} if "workers" in inspect.signature(compute_results).parameters else {}
    started = time.perf_counter()
    with ResultsStore(out / "results.sqlite") as store:
        compute_results(store, out, infos, Labelling(), models=list(MODELS), seed=0, grid=grid,
                        config={"models": list(MODELS), "tracks": list(TRACKS), "conditions": list(CONDITIONS),
                                "laps": 2, "quick": False}, curve_thetas=curve, **workers)
    evaluated = time.perf_counter()
    render_report(out)
    return {"evaluation": evaluated - started, "report": time.perf_counter() - evaluated,
            "total": time.perf_counter() - started}


def step(work: Path, runs_per_cell: int, frames: int, profile: Path | None = None) -> dict[str, float]:
    """Make the folder under WORK/study and time the step on it with the `selforacle` on the path; seconds."""
    out = work / "study"
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    t0 = time.perf_counter()
    infos, curve, grid = make_folder(out, runs_per_cell=runs_per_cell, frames=frames)
    print(f"made a {len(grid)}-run, {len(infos)}-monitor folder in {time.perf_counter() - t0:.0f} s", flush=True)
    profiler = cProfile.Profile() if profile else None
    cpu = time.process_time()
    if profiler:
        profiler.enable()
    seconds = evaluate_and_report(out, infos, curve, grid)
    if profiler:
        profiler.disable()
        profiler.dump_stats(profile)
        pstats.Stats(str(profile)).sort_stats("cumulative").print_stats(40)
    return {**seconds, "cpu": time.process_time() - cpu, "runs": len(grid), "monitors": len(infos)}


def same_outputs(a: Path, b: Path) -> tuple[int, list[str]]:
    """How many of the step's files (report/*.csv, scores/**/*.csv) and the stored results two folders hold, and
    the ones that differ."""
    from selforacle.evaluation.store import ResultsStore

    names = sorted({p.relative_to(a).as_posix() for p in [*a.glob("report/*.csv"), *a.glob("scores/**/*.csv")]})
    differ = [n for n in names if not (b / n).is_file() or (a / n).read_bytes() != (b / n).read_bytes()]
    with ResultsStore(a / "results.sqlite", read_only=True) as sa, ResultsStore(b / "results.sqlite",
                                                                                 read_only=True) as sb:
        if sa.results() != sb.results():
            differ.append("stored results")
    return len(names) + 1, differ


def compare(baseline: str, args: argparse.Namespace) -> None:
    """The step at `baseline` (a git worktree, run by this interpreter) and at this checkout, on the same folder."""
    import json
    import subprocess
    import sys

    from benchmarks.bench_study import checkout, git, tree_env
    from benchmarks.common import commit, publish

    repo = Path(__file__).resolve().parent.parent
    work = args.work or Path(tempfile.mkdtemp(prefix="bench-report-"))
    base = checkout(baseline, work / "baseline")
    times = {}
    try:
        for label, tree in (("baseline", base), ("HEAD", repo)):
            env = tree_env(tree)
            env["PYTHONPATH"] += f":{repo}"  # this script, the code under test from the tree
            cmd = [sys.executable, "-m", "benchmarks.bench_report_step", "--step-only", "--work",
                   str(work / label), "--runs-per-cell", str(args.runs_per_cell), "--frames", str(args.frames)]
            done = subprocess.run(cmd, check=True, env=env, cwd=repo, capture_output=True, text=True)
            times[label] = json.loads(done.stdout.strip().splitlines()[-1])
            print(label, times[label], flush=True)
        compared, differ = same_outputs(work / "baseline" / "study", work / "HEAD" / "study")
    finally:
        git("worktree", "remove", "--force", str(base))
        if args.work is None:
            shutil.rmtree(work, ignore_errors=True)
    b, h = times["baseline"], times["HEAD"]
    rows = [[label, f"{b[part]:.1f}", f"{h[part]:.1f}", f"{h[part] / b[part]:.2f}"]
            for part, label in (("evaluation", "evaluation"), ("report", "report"), ("total", "total"),
                                ("cpu", "CPU of the main process"))]
    command = f"python -m benchmarks.bench_report_step --baseline {baseline}" + (
        f" --runs-per-cell {args.runs_per_cell}" if args.runs_per_cell != 1 else "")
    intro = (f"The study's evaluation and report step (`compute_results` with the safety-cost curve, then "
             f"`render_report`, Markdown and HTML) on a synthetic folder of {h['runs']} runs of {args.frames} "
             f"frames and {h['monitors']} monitors, with {len(DRIVEN)} driven handover points on every run (the "
             f"folder's shape: this script's docstring), at {git('rev-parse', '--short', baseline)} and at "
             f"{commit()}, one after the other on the same machine; two worker processes where the code takes "
             f"them (the study's default `--workers 2`), whose CPU the last row leaves out. Outputs compared (report/*.csv, "
             f"scores/*.csv, the stored results): {compared - len(differ)} of {compared} equal"
             + (f"; differing: {', '.join(differ)}" if differ else "") + ".")
    publish("report-step", "Evaluation and report of a complete-size study folder", command, intro,
            ["part", "baseline s", "HEAD s", "ratio"], rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, help="folder for the synthetic study (default: a temporary one)")
    ap.add_argument("--runs-per-cell", type=int, default=1, help="runs per model, track and condition")
    ap.add_argument("--frames", type=int, default=3738, help="frames per run")
    ap.add_argument("--baseline", help="also time the step at this commit and compare the outputs")
    ap.add_argument("--profile", type=Path, help="write a cProfile of the step to this file (no results file)")
    ap.add_argument("--step-only", action="store_true", help="time the step and print its seconds as JSON")
    args = ap.parse_args()
    if args.baseline:
        compare(args.baseline, args)
        return
    work = args.work or Path(tempfile.mkdtemp(prefix="bench-report-"))
    try:
        seconds = step(work, args.runs_per_cell, args.frames, args.profile)
    finally:
        if args.work is None:
            shutil.rmtree(work, ignore_errors=True)
    if args.step_only:
        import json

        print(json.dumps(seconds))
        return
    print({k: round(v, 1) for k, v in seconds.items()})


if __name__ == "__main__":
    main()
