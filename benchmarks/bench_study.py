"""The same study subset at a baseline commit and at HEAD, in one invocation on one machine: each step's time and
the ratio, and whether the driving logs are equal frame for frame.

    .venv/bin/python -m benchmarks.bench_study [--baseline 5a6dbe7] [--work DIR] [--tracks lake]
                                               [--conditions nominal,fog] [--monitors sae] [--workers 2]

Each commit is checked out into its own git worktree under --work and run by this checkout's interpreter with
that worktree first on PYTHONPATH (the same installed libraries for both). Both drive the baseline's shipped
driving-model weights (copied into the HEAD worktree), so that a difference in the logs is the code's and not
the weights'. The study is `study --models dave2 --tracks T --conditions C --laps 1 --monitors M --healing
handover --healing-monitors M`: collection, monitor training and simulations, scoring, evaluation and report,
and the closed loop, each timed by the study itself (its `time/<step>` steps) and read back through
`ResultsStore(read_only=True)`. Absolute times on this machine vary from run to run; the ratio of the two, run
one after the other, is the figure that counts. Results go to benchmarks/results-study-speed.md.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

from benchmarks.common import publish
from selforacle.evaluation.step_keys import TIME
from selforacle.evaluation.store import ResultsStore

REPO = Path(__file__).resolve().parents[1]
#: The commit the speed targets are measured against.
BASELINE = "5a6dbe7"
#: Columns of a driving log that the driving decides (the images' file names and timings are not compared).
DRIVING_COLUMNS = ("steering", "throttle", "brake", "speed", "cte", "crashed", "obe", "misbehaviour")


def git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True, check=True).stdout.strip()


def checkout(rev: str, where: Path) -> Path:
    """A detached worktree of `rev` at `where` (reused when it is there)."""
    if not (where / "src" / "selforacle").is_dir():
        git("worktree", "add", "--force", "--detach", str(where), rev)
    return where


def run_study(tree: Path, out: Path, args: argparse.Namespace) -> float:
    """Run the study subset with the code of `tree`; returns its wall time in seconds."""
    env = {"PYTHONPATH": str(tree / "src"), "PATH": str(Path(sys.executable).parent) + ":/usr/bin:/bin"}
    cmd = [sys.executable, "-m", "selforacle.cli", "-q", "study", "--out", str(out), "--models", "dave2",
           "--tracks", args.tracks, "--conditions", args.conditions, "--laps", "1", "--monitors", args.monitors,
           "--workers", str(args.workers), "--healing", "handover", "--healing-monitors", args.monitors]
    started = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, cwd=tree)
    return time.perf_counter() - started


def step_times(out: Path) -> dict[str, float]:
    """Seconds of each study step, as the study stored them."""
    with ResultsStore(out / "results.sqlite", read_only=True) as store:
        steps = store.steps()
    return {str(k).removeprefix(TIME): float(info.get("seconds") or 0.0)
            for k, info in zip(steps["key"], steps["info"], strict=True) if str(k).startswith(TIME)}


def equal_logs(a: Path, b: Path) -> tuple[int, list[str]]:
    """(runs compared, runs whose driving columns differ) between two studies' grid recordings."""
    runs = sorted(p.parent.name for p in (a / "grid" / "recordings").glob("*/driving_log.csv"))
    differ = []
    for run in runs:
        left = pd.read_csv(a / "grid" / "recordings" / run / "driving_log.csv")
        other = b / "grid" / "recordings" / run / "driving_log.csv"
        if not other.is_file():
            differ.append(run)
            continue
        right = pd.read_csv(other)
        cols = [c for c in DRIVING_COLUMNS if c in left and c in right]
        if len(left) != len(right) or not left[cols].equals(right[cols]):
            differ.append(run)
    return len(runs), differ


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--baseline", default=BASELINE, help="baseline commit (default %(default)s)")
    p.add_argument("--work", type=Path, default=None, help="where the worktrees and studies go (kept; default a "
                                                            "temporary folder, removed)")
    p.add_argument("--tracks", default="lake")
    p.add_argument("--conditions", default="nominal,fog")
    p.add_argument("--monitors", default="sae")
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args(argv)
    work = args.work or Path(tempfile.mkdtemp(prefix="bench-study-"))
    base_rev, head_rev = git("rev-parse", "--short", args.baseline), git("rev-parse", "--short", "HEAD")
    try:
        base = checkout(args.baseline, work / "baseline")
        head = checkout("HEAD", work / "head")
        for weights in (base / "src" / "selforacle" / "weights").glob("*.pt"):
            shutil.copy2(weights, head / "src" / "selforacle" / "weights" / weights.name)
        times: dict[str, dict[str, float]] = {}
        walls: dict[str, float] = {}
        for label, tree in (("baseline", base), ("HEAD", head)):
            out = work / f"study-{label}"
            walls[label] = run_study(tree, out, args)
            times[label] = step_times(out)
        compared, differ = equal_logs(work / "study-baseline", work / "study-HEAD")
    finally:
        if args.work is None:
            for tree in (work / "baseline", work / "head"):
                subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(tree)], check=False)
            shutil.rmtree(work, ignore_errors=True)
    steps = list(dict.fromkeys([*times["baseline"], *times["HEAD"]]))
    rows = [[s, f"{times['baseline'].get(s, 0.0):.0f}", f"{times['HEAD'].get(s, 0.0):.0f}",
             f"{times['HEAD'][s] / times['baseline'][s]:.2f}" if times["baseline"].get(s) and s in times["HEAD"]
             else "n.a."] for s in steps]
    rows.append(["whole invocation (wall)", f"{walls['baseline']:.0f}", f"{walls['HEAD']:.0f}",
                 f"{walls['HEAD'] / walls['baseline']:.2f}"])
    logs = (f"The driving logs of the {compared} grid runs are equal frame for frame ({', '.join(DRIVING_COLUMNS)})."
            if not differ else f"The driving logs differ in {len(differ)} of {compared} grid runs: {', '.join(differ)}.")
    intro = (f"Baseline {base_rev}, HEAD {head_rev}, both with the baseline's driving-model weights, run one after "
             f"the other: `study --models dave2 --tracks {args.tracks} --conditions {args.conditions} --laps 1 "
             f"--monitors {args.monitors} --workers {args.workers} --healing handover --healing-monitors "
             f"{args.monitors}`. Seconds per step as each study stored them; ratio HEAD / baseline. {logs}")
    command = "python -m benchmarks.bench_study " + " ".join(argv if argv is not None else sys.argv[1:])
    publish("study-speed", "The study at a baseline commit and at HEAD", command.strip(), intro,
            ["step", "baseline s", "HEAD s", "ratio"], rows)


if __name__ == "__main__":
    main()
