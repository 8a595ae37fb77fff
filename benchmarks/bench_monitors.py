"""Training frames/s, batched scoring frames/s and online per-frame latency for every monitor kind.

Run: .venv/bin/python -m benchmarks.bench_monitors [--frames 600] [--epochs 2]
Training and batched scoring use the default torch threads (2 cores); the online latency (preprocess + model +
filter, one raw 160x320 frame at a time, through OnlineOracle.step) uses one thread.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from benchmarks.common import write_results
from selforacle.monitors import make
from selforacle.oracle import OnlineOracle
from selforacle.sim.synthetic import road_frames

KINDS = ("sae", "dae", "cae", "vae", "lstm")


def bench(kind: str, raw: np.ndarray, epochs: int) -> dict[str, float]:
    torch.set_num_threads(2)
    m = make(kind, epochs=epochs, calibration_split=0.2)
    prepared = np.stack([m.preprocess(f) for f in raw])
    t = time.perf_counter()
    m.fit(prepared)
    train_time = time.perf_counter() - t
    trained_frames = m.training_["training_frames"] * epochs
    t = time.perf_counter()
    m.score(prepared)
    score_fps = len(prepared) / (time.perf_counter() - t)
    torch.set_num_threads(1)
    oracle = OnlineOracle(m, epsilon=0.05)
    for f in raw[:20]:
        oracle.step(f)
    times = []
    for f in raw[20:220]:
        t = time.perf_counter()
        oracle.step(f)
        times.append(time.perf_counter() - t)
    ms = np.array(times) * 1e3
    return {"train_fps": trained_frames / train_time, "score_fps": score_fps,
            "latency_median_ms": float(np.median(ms)), "latency_p95_ms": float(np.percentile(ms, 95))}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--epochs", type=int, default=2)
    args = parser.parse_args()
    raw = road_frames(args.frames, seed=0)
    rows = []
    for kind in KINDS:
        r = bench(kind, raw, args.epochs)
        rows.append(f"| {kind} | {r['train_fps']:.0f} | {r['score_fps']:.0f} | {r['latency_median_ms']:.2f} | "
                    f"{r['latency_p95_ms']:.2f} |")
        print(rows[-1], flush=True)
    body = (f"Synthetic 160x320 frames ({args.frames}), prepared to 80x160; {args.epochs} epochs, batch 64.\n\n"
            "| kind | training frames/s (2 threads) | batched scoring frames/s (2 threads) | online latency median ms "
            "(1 thread) | online p95 ms |\n|---|---|---|---|---|\n" + "\n".join(rows) +
            "\n\nOnline latency = `OnlineOracle.step(raw_frame)`: crop + resize + model + filter + state, one frame."
            f" 1-minute load average at the end: {os.getloadavg()[0]:.1f} (about 1 = this benchmark alone).")
    print(write_results("monitors", "Monitor speed", "python -m benchmarks.bench_monitors "
                        f"--frames {args.frames} --epochs {args.epochs}", body))


if __name__ == "__main__":
    main()
