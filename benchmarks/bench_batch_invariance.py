"""Would runs stepped side by side, their frames batched through one network call, drive as one run at a time does?

    .venv/bin/python -m benchmarks.bench_batch_invariance [--frames 64] [--batches 2,4,8,16]

For each shipped driving model (DAVE-2 and Epoch: one frame per call) and each runtime (torch, and onnxruntime,
the study's), `--frames` simulator-like frames (the synthetic road, DAVE-2's preprocessing) are steered one at a
time and in batches of each size, on one thread. A driving log is identical only if every steering is
bit-for-bit the same, so the table gives the share of frames whose steering differs and the largest difference,
beside the per-frame time of each batch size (with the machine's load: the timings are only comparable within
one run). Results: benchmarks/results-batch-invariance.md.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import torch

from benchmarks.common import publish

MODELS = ("dave2", "epoch")
#: One preprocessed frame, channels first.
ROWS_SHAPE = (3, 66, 200)


def per_frame_ms(network, x: np.ndarray, batch: int, repeats: int = 3) -> float:
    """Median over `repeats` of the per-frame milliseconds of steering `x` in batches of `batch`."""
    times = []
    network(x[:batch])  # warm-up
    for _ in range(repeats):
        started = time.perf_counter()
        for i in range(0, len(x), batch):
            network(x[i:i + batch])
        times.append((time.perf_counter() - started) / len(x) * 1000)
    return float(np.median(times))


def networks(agent) -> dict[str, object]:
    """runtime -> the agent's network as a function of a float32 batch (N, 3, H, W) -> steering (N,)."""
    from selforacle.sdc.agent import export_agent_network

    model = agent.model.eval()

    def on_torch(x: np.ndarray) -> np.ndarray:
        with torch.inference_mode():
            return model(torch.from_numpy(x)).numpy().ravel()

    onnx = export_agent_network(model, agent.name, np.zeros((1, *ROWS_SHAPE), np.float32))
    return {"torch": on_torch, "onnx": lambda x: onnx(x).ravel()}


def _ort_version() -> str:
    import onnxruntime

    return onnxruntime.__version__


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=64)
    parser.add_argument("--batches", default="2,4,8,16")
    args = parser.parse_args()
    torch.set_num_threads(1)
    from selforacle.sdc.agent import load_agent
    from selforacle.sdc.model_input import to_tensor_layout
    from selforacle.sim.synthetic import road_frames

    batches = [int(b) for b in args.batches.split(",")]
    frames = road_frames(args.frames, seed=3)
    rows = []
    for name in MODELS:
        agent = load_agent(name)
        x = np.stack([to_tensor_layout(agent.preprocessing(f)) for f in frames])
        for runtime, network in networks(agent).items():
            single = np.concatenate([network(x[i:i + 1]) for i in range(len(x))])
            rows.append([name, runtime, 1, "0%", "0", f"{per_frame_ms(network, x, 1):.2f}"])
            for b in batches:
                batched = np.concatenate([network(x[i:i + b]) for i in range(0, len(x), b)])
                differ = float((batched != single).mean())
                rows.append([name, runtime, b, f"{100 * differ:.0f}%",
                             f"{np.abs(batched - single).max():.1e}", f"{per_frame_ms(network, x, b):.2f}"])
    intro = (f"{args.frames} frames, torch {torch.__version__}, onnxruntime {_ort_version()}, one thread; "
             f"1-minute load average {os.getloadavg()[0]:.1f} at the end (the times are comparable within this table only). A batched "
             "steering that differs from the batch of one in any bit makes a different driving log.")
    command = "python -m benchmarks.bench_batch_invariance " + " ".join(sys.argv[1:])
    publish("batch-invariance", "Batched steering against one frame at a time", command.strip(), intro,
            ["model", "runtime", "batch", "frames whose steering differs", "largest difference", "ms per frame"],
            rows)


if __name__ == "__main__":
    main()
