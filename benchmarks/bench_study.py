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
`ResultsStore(read_only=True)`. Then each commit's CPU per frame of one open-loop and one closed-loop run
(benchmarks/frame_cost.py), which a subset this small hides under its fixed costs. Absolute times on this
machine vary from run to run; the ratio of the two, run one after the other, is the figure that counts.
Results go to benchmarks/results-study-speed.md, one section per baseline.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

from benchmarks.common import publish_section
from selforacle.evaluation.store import ResultsStore
from selforacle.report.tables import markdown_rows, study_step_seconds

REPO = Path(__file__).resolve().parents[1]
#: The commit the speed targets are measured against.
BASELINE = "5a6dbe7"
#: Since this commit the camera delivers the decoded JPEG (as the Udacity simulator does) and the driving model
#: steers from it; before it, from the raw render: logs against an older baseline cannot be equal.
JPEG_CAMERA = "3e33168"
#: Rounds of the per-frame measurement, alternating baseline and HEAD; the smallest of each is kept.
FRAME_ROUNDS = 2
#: Columns of a driving log that the driving decides (the images' file names and timings are not compared).
DRIVING_COLUMNS = ("steering", "throttle", "brake", "speed", "cte", "crashed", "obe", "misbehaviour")


def git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True, check=True).stdout.strip()


def is_ancestor(older: str, rev: str) -> bool:
    """True when commit `older` is `rev` or one of its ancestors."""
    return subprocess.run(["git", "-C", str(REPO), "merge-base", "--is-ancestor", older, rev],
                          capture_output=True).returncode == 0


def checkout(rev: str, where: Path) -> Path:
    """A detached worktree of `rev` at `where` (reused when it is there)."""
    if not (where / "src" / "selforacle").is_dir():
        git("worktree", "add", "--force", "--detach", str(where), rev)
    return where


def tree_env(tree: Path) -> dict[str, str]:
    """The environment that runs `tree`'s code with this checkout's interpreter and installed libraries."""
    return {"PYTHONPATH": str(tree / "src"), "PATH": str(Path(sys.executable).parent) + ":/usr/bin:/bin"}


def run_study(tree: Path, out: Path, args: argparse.Namespace) -> float:
    """Run the study subset with the code of `tree`; returns its wall time in seconds."""
    cmd = [sys.executable, "-m", "selforacle.cli", "-q", "study", "--out", str(out), "--models", "dave2",
           "--tracks", args.tracks, "--conditions", args.conditions, "--laps", "1", "--monitors", args.monitors,
           "--workers", str(args.workers), "--healing", "handover", "--healing-monitors", args.monitors]
    started = time.perf_counter()
    subprocess.run(cmd, check=True, env=tree_env(tree), cwd=tree)
    return time.perf_counter() - started


def frame_costs(tree: Path) -> dict[str, float]:
    """CPU ms per frame of an open-loop and a closed-loop run with the code of `tree` (benchmarks/frame_cost.py)."""
    out = subprocess.run([sys.executable, str(REPO / "benchmarks" / "frame_cost.py")], check=True,
                         env=tree_env(tree), cwd=tree, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def step_times(out: Path) -> dict[str, float]:
    """Seconds of each study step, as the study stored them."""
    with ResultsStore(out / "results.sqlite", read_only=True) as store:
        steps = store.steps()
    return study_step_seconds(steps)[0]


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
        frames: dict[str, dict[str, float]] = {"baseline": {}, "HEAD": {}}
        for _ in range(FRAME_ROUNDS):
            for label, tree in (("baseline", base), ("HEAD", head)):
                for loop, ms in frame_costs(tree).items():
                    frames[label][loop] = min(ms, frames[label].get(loop, float("inf")))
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
    for loop in frames["HEAD"]:
        rows.append([f"{loop}, CPU ms per frame", f"{frames['baseline'][loop]:.2f}", f"{frames['HEAD'][loop]:.2f}",
                     f"{frames['HEAD'][loop] / frames['baseline'][loop]:.2f}"])
    logs = (f"The driving logs of the {compared} grid runs are equal frame for frame ({', '.join(DRIVING_COLUMNS)})."
            if not differ else f"The driving logs differ in {len(differ)} of {compared} grid runs: {', '.join(differ)}.")
    intro = (f"Baseline {base_rev}, HEAD {head_rev}, both with the baseline's driving-model weights, run one after "
             f"the other: `study --models dave2 --tracks {args.tracks} --conditions {args.conditions} --laps 1 "
             f"--monitors {args.monitors} --workers {args.workers} --healing handover --healing-monitors "
             f"{args.monitors}`. Seconds per step as each study stored them; ratio HEAD / baseline. The last rows "
             "are one dave2 run on lake under snow, 60 simulated seconds, open loop and closed loop (an SAE "
             "watching, handover), CPU per frame after start-up (benchmarks/frame_cost.py; the smallest of "
             f"{FRAME_ROUNDS} rounds each): a study subset this small is dominated by fixed costs (process "
             f"start-up, model loading, exports), a full study by its frames. {logs}")
    if differ and not is_ancestor(JPEG_CAMERA, args.baseline):
        intro += (f" The baseline predates commit {JPEG_CAMERA}, after which the camera delivers the decoded "
                  "JPEG, as the Udacity simulator does, and the driving model steers from it (at the baseline "
                  "from the raw render): the rendered frames are the same, the steering parts in the first "
                  "frame, so equal logs against this baseline are not to be had without undoing that fix.")
    given = argv if argv is not None else sys.argv[1:]
    shown = ["DIR" if i and given[i - 1] == "--work" else a for i, a in enumerate(given)]
    command = "python -m benchmarks.bench_study " + " ".join(shown)
    table = "\n".join(markdown_rows(["step", "baseline s", "HEAD s", "ratio"], rows))
    publish_section("study-speed", "The study at a baseline commit and at HEAD", f"Against {base_rev}",
                    command.strip(), intro.strip() + "\n\n" + table)


if __name__ == "__main__":
    main()
