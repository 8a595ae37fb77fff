"""How a study worker's memory grows with the runs it drives: resident memory after each run of one process.

    .venv/bin/python -m benchmarks.bench_worker_memory [--tracks lake,jungle,mountain,road:1-6] [--rounds 2]
                                                       [--seconds 20] [--model dave2] [--conditions snow]
                                                       [--name worker-memory]

One process drives, as a study worker does, a short rendered and recorded run (`--seconds` of simulated time) on
each track under each condition in turn, `--rounds` times over, with the driving model loaded once
(`grid.worker_agent`). After each run it reads the process's resident set (VmRSS), its peak (VmHWM) and how many
render and transform states Panda3D holds that nothing uses. A worker whose memory settles after the first round
holds caches; one that keeps growing on runs it has not driven before keeps something of each. Results go to
benchmarks/results-<name>.md.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import publish


def memory_mb() -> tuple[float, float]:
    """(resident, peak resident) memory of this process in MB, from /proc/self/status."""
    fields = {}
    for line in Path("/proc/self/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            fields[key] = float(value.split()[0]) / 1024
    return fields["VmRSS"], fields["VmHWM"]


def unused_states() -> int:
    """Panda3D's interned render and transform states that nothing holds (its caches keep them)."""
    import panda3d.core as p3d

    return p3d.RenderState.get_num_unused_states() + p3d.TransformState.get_num_unused_states()


def main(argv: list[str] | None = None) -> None:
    from selforacle.sim.tracks import parse_tracks
    from selforacle.study import grid

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tracks", default="lake,jungle,mountain,road:1-6")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--model", default="dave2")
    ap.add_argument("--conditions", "--condition", default="snow", help="comma-separated, each in turn")
    ap.add_argument("--name", default="worker-memory")
    ap.add_argument("--runtime", default="onnx")
    args = ap.parse_args(argv)
    tracks = parse_tracks(args.tracks)
    conditions = [c for c in args.conditions.split(",") if c]
    rows, start = [], memory_mb()[0]
    work = Path(tempfile.mkdtemp(prefix="worker-memory-"))
    try:
        for rnd in range(1, args.rounds + 1):
            for track, condition in ((t, c) for t in tracks for c in conditions):
                began = time.perf_counter()
                agent = grid.worker_agent(args.model, args.runtime)
                out = work / f"{rnd}-{track.replace(':', '')}-{condition}"
                summary = grid.drive(agent, track, condition, "normal", 1, out, max_seconds=args.seconds)
                shutil.rmtree(out, ignore_errors=True)
                rss, peak = memory_mb()
                rows.append([rnd, track, condition, summary["frames"], f"{rss:.0f}", f"{peak:.0f}",
                             unused_states(), f"{time.perf_counter() - began:.1f}"])
                print(*rows[-1], flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    intro = (f"One process drives {args.model} under {', '.join(conditions)} for {args.seconds:g} s of simulated "
             f"time (rendered, recorded) on each of {len(tracks)} tracks, {args.rounds} rounds; resident memory "
             f"before the first run {start:.0f} MB. *rss*: resident memory after the run, *peak*: the process's "
             "peak so far, *unused states*: Panda3D's render and transform states that nothing holds.")
    publish(args.name, "Memory of a study worker over the runs it drives",
            "python -m benchmarks.bench_worker_memory " + " ".join(sys.argv[1:] if argv is None else argv), intro,
            ["round", "track", "condition", "frames", "rss MB", "peak MB", "unused states", "wall s"], rows)


if __name__ == "__main__":
    main()
