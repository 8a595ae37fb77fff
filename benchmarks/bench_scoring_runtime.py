"""Batched scoring of a study's monitors on one core: torch against onnxruntime (`monitors.onnx_scoring`).

    .venv/bin/python -m benchmarks.bench_scoring_runtime --study DIR [--run dave2-lake-snow] [--frames 1500]

Each monitor file of the study folder (DIR/monitors/<kind>.pt) scores the first `frames` frames of one grid
recording (decoded once per monitor, not timed), first on torch (torch.set_num_threads(1)), then on onnxruntime
(one intra-op thread), each after a warm-up call on 64 frames; the table gives ms per scored frame, the speed-up and the largest relative difference
of the scores. Writes benchmarks/results-scoring-runtime.md.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from benchmarks.common import publish  # noqa: E402
from selforacle.data.recordings import load_frames_shared, read_recording  # noqa: E402
from selforacle.monitors import load_monitor  # noqa: E402
from selforacle.monitors.onnx_scoring import onnx_scoring  # noqa: E402

HEAD = ("monitor", "frames", "torch ms/frame", "onnx ms/frame", "speed-up", "max relative difference",
        "on onnxruntime")


def bench(path: Path, recording, frames: int) -> tuple[str, ...]:
    """One table row (HEAD): torch and onnx ms per scored frame of the monitor file at `path`."""
    monitor = load_monitor(path)
    mask = monitor.score_mask(np.zeros(len(recording), dtype=np.int64))
    mask[frames:] = False
    batch, rows = load_frames_shared(recording, {"m": (monitor.preprocess, mask)})["m"]
    monitor.score_selected(batch[:64])  # warm-up: the first call allocates
    started = time.perf_counter()
    expected = monitor.score_selected(batch)
    torch_ms = (time.perf_counter() - started) * 1e3 / len(rows)
    onnx_scoring(monitor)
    monitor.score_selected(batch[:64])
    started = time.perf_counter()
    got = monitor.score_selected(batch)
    onnx_ms = (time.perf_counter() - started) * 1e3 / len(rows)
    ok = ~np.isnan(expected)
    diff = float(np.max(np.abs(got[ok] - expected[ok]) / np.maximum(np.abs(expected[ok]), 1e-12)))
    how = "fused error graph" if monitor.error_graph_ is not None else "parts: " + ", ".join(monitor.onnx_parts())
    return (path.stem, str(len(rows)), f"{torch_ms:.2f}", f"{onnx_ms:.2f}", f"{torch_ms / onnx_ms:.2f}x",
            f"{diff:.1e}", how)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", type=Path, required=True, help="A finished study folder.")
    parser.add_argument("--run", default="dave2-lake-snow", help="The grid recording scored.")
    parser.add_argument("--frames", type=int, default=1500)
    parser.add_argument("--kinds", default="sae,dae,cae,vae,lstm")
    args = parser.parse_args()
    torch.set_num_threads(1)
    recording = read_recording(args.study / "grid" / "recordings" / args.run)
    rows = [bench(args.study / "monitors" / f"{kind}.pt", recording, args.frames) for kind in args.kinds.split(",")]
    publish("scoring-runtime", "Batched scoring: torch against onnxruntime, one core",
            "python -m benchmarks.bench_scoring_runtime " + " ".join(sys.argv[1:]),
            f"The first {args.frames} frames of `{args.run}`; one thread on each runtime; decoding not "
            "timed; each runtime warmed up on 64 frames first. DeepRoad's VGG19 is left on torch: on onnxruntime it was 1.02-1.09x (42 ms a frame either way). "
            "The machine's speed varies: within one session SAE on torch took 0.73 to 1.31 ms a frame in different runs, "
            "onnxruntime 0.35 to 0.49, so compare the two columns of a row, not rows of different runs.", HEAD, rows)

if __name__ == "__main__":
    main()
