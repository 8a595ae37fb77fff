"""Peak memory of fitting an image monitor on recordings: after decoding its training frames and after its fit.

    .venv/bin/python -m benchmarks.bench_training_memory --recordings DIR [DIR ...] [--kind sae] [--epochs 1]

Decodes and prepares the centre frames of every recording as the study's training step does
(`monitors.pipeline.load_training_frames`), then fits `--kind` on them for `--epochs`; after each it reads the
process's resident memory (VmRSS) and its peak (VmHWM). Use a finished study's collections (`DIR/data/collect-*`)
as the recordings. Results go to benchmarks/results-training-memory.md.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from benchmarks.bench_worker_memory import memory_mb
from benchmarks.common import publish


def memory_cells() -> list[str]:
    """The rss and peak MB table cells of this process now."""
    return [f"{v:.0f}" for v in memory_mb()]


def main(argv: list[str] | None = None) -> None:
    from selforacle.monitors import make
    from selforacle.monitors.pipeline import load_training_frames

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recordings", nargs="+", type=Path, required=True)
    ap.add_argument("--kind", default="sae")
    ap.add_argument("--epochs", type=int, default=1)
    ap.add_argument("--group", default="", help="kinds fitted as the study's training step fits them "
                    "(`study.jobs.train_group`: one decode, then each fit), e.g. sae,lstm; instead of --kind")
    args = ap.parse_args(argv)
    if args.group:
        return group(args)
    rows = [["start", "", "", *memory_cells(), ""]]
    started = time.perf_counter()
    monitor = make(args.kind, epochs=args.epochs)
    data = load_training_frames(monitor, args.recordings)
    rows.append(["training frames decoded", str(len(data.frames)), f"{data.frames.nbytes / 1e6:.0f}",
                 *memory_cells(), f"{time.perf_counter() - started:.0f}"])
    started = time.perf_counter()
    monitor.fit(data.frames, data.groups)
    rows.append([f"{args.kind} fitted ({args.epochs} epoch(s))", str(len(data.frames)), "",
                 *memory_cells(), f"{time.perf_counter() - started:.0f}"])
    intro = (f"{len(args.recordings)} recordings, {len(data.frames):,} prepared centre frames of "
             f"{tuple(data.frames.shape[1:])} ({data.frames.dtype}); one process, read from /proc/self/status.")
    command = (f"python -m benchmarks.bench_training_memory --recordings DIR/data/collect-* --kind {args.kind} "
               f"--epochs {args.epochs}")
    publish("training-memory", "Peak memory of fitting a monitor", command, intro,
            ["stage", "frames", "frames MB", "rss MB", "peak MB", "wall s"], rows)


def group(args: argparse.Namespace) -> None:
    """The study's training step on the recordings: resident memory as each fit begins and after the last."""
    from selforacle.evaluation.store import ResultsStore
    from selforacle.study.jobs import train_group

    kinds = [k for k in args.group.split(",") if k]
    started = time.perf_counter()
    rows = [["start", *memory_cells(), ""]]

    def log(message: str) -> None:
        rows.append([message.split(" on ")[0] + " begins", *memory_cells(),
                     f"{time.perf_counter() - started:.0f}"])

    with tempfile.TemporaryDirectory() as tmp, ResultsStore(Path(tmp) / "results.sqlite") as store:
        train_group(store, Path(tmp), [(k, {"epochs": args.epochs}) for k in kinds], args.recordings, False, log)
    rows.append(["every fit done", *memory_cells(), f"{time.perf_counter() - started:.0f}"])
    publish("training-memory", "Peak memory of the study's training step",
            f"python -m benchmarks.bench_training_memory --recordings DIR/data/collect-* --group {args.group} "
            f"--epochs {args.epochs}", f"{len(args.recordings)} recordings; one process, read from /proc/self/status.",
            ["stage", "rss MB", "peak MB", "wall s"], rows)


if __name__ == "__main__":
    main()
