"""Per-frame latency of the driving agents on one core: `agent.predict(frame)` on torch against onnxruntime.

    .venv/bin/python -m benchmarks.bench_agent_runtime [--frames 200] [--warmup 20] [--rounds 4]

The shipped DAVE-2, Epoch and Chauffeur (`load_agent(name, runtime=...)`), torch.set_num_threads(1) and
onnxruntime with one intra-op thread; a frame is a random 160x320 RGB image (the latency does not depend on
it), so each time includes the preprocessing (crop, resize, YUV) and, for Chauffeur, the LSTM head on torch.
The two runtimes alternate in `rounds` blocks so that a change of machine load hits both. Prints a markdown
table of medians (wall and process CPU, ms).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from selforacle.sdc.agent import load_agent  # noqa: E402
from selforacle.sdc.models import MODELS  # noqa: E402


def timed(agent, frames: np.ndarray) -> tuple[list[float], list[float]]:
    """Wall and process-CPU milliseconds of `agent.predict` on each frame."""
    wall, cpu = [], []
    for frame in frames:
        t, c = time.perf_counter(), time.process_time()
        agent.predict(frame)
        cpu.append((time.process_time() - c) * 1e3)
        wall.append((time.perf_counter() - t) * 1e3)
    return wall, cpu


def bench(name: str, frames: np.ndarray, warmup: int, rounds: int) -> tuple[float, float, float, float]:
    """(torch wall, torch CPU, onnx wall, onnx CPU): medians in ms per frame."""
    agents = {runtime: load_agent(name, runtime=runtime) for runtime in ("torch", "onnx")}
    samples: dict[str, tuple[list[float], list[float]]] = {r: ([], []) for r in agents}
    for agent in agents.values():
        timed(agent, frames[:warmup])
    for block in np.array_split(frames, rounds):
        for runtime, agent in agents.items():
            wall, cpu = timed(agent, block)
            samples[runtime][0].extend(wall)
            samples[runtime][1].extend(cpu)
    return tuple(statistics.median(s) for r in ("torch", "onnx") for s in samples[r])  # type: ignore[return-value]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=4)
    args = parser.parse_args()
    torch.set_num_threads(1)
    frames = np.random.default_rng(0).integers(0, 256, (args.frames, 160, 320, 3), dtype=np.uint8)
    print(f"`agent.predict(frame)`, {args.frames} frames after {args.warmup} warm-up, one thread; medians [ms]\n")
    print("| model | torch wall | torch CPU | onnx wall | onnx CPU | speed-up (wall) |")
    print("|---|---:|---:|---:|---:|---:|")
    for name in MODELS:
        tw, tc, ow, oc = bench(name, frames, args.warmup, args.rounds)
        print(f"| {name} | {tw:.2f} | {tc:.2f} | {ow:.2f} | {oc:.2f} | {tw / ow:.1f}x |", flush=True)


if __name__ == "__main__":
    main()
