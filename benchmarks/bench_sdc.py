"""Per-frame inference time of the driving models on one CPU core, written to benchmarks/results-sdc.md.

    .venv/bin/python benchmarks/bench_sdc.py [--frames 300] [--append-grid-estimate]

Measures, with torch.set_num_threads(1): the network alone on a 66x200 YUV input, and the whole agent call
(crop, resize, YUV, network, throttle rule; for Chauffeur the CNN on the new frame plus the LSTM over the last
`sequence_length` cached features). Median and 90th percentile over `--frames` calls after a warm-up. Uses the
shipped default weights when they exist (random weights time the same).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from benchmarks.common import results_path  # noqa: E402
from selforacle.sdc.agent import Agent, load_agent
from selforacle.sdc.model_input import DrivingPreprocessing
from selforacle.sdc.models import MODELS, build_model, count_parameters
from selforacle.sdc.weights import default_weights_path

RESULTS = results_path("sdc")


def _agent(name: str) -> Agent:
    if default_weights_path(name).is_file():
        return load_agent(name)
    return Agent(build_model(name).eval(), name, DrivingPreprocessing())


def _time(fn, n: int) -> tuple[float, float]:
    for _ in range(20):
        fn()
    samples = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        samples.append((time.perf_counter() - t) * 1000)
    samples.sort()
    return statistics.median(samples), samples[int(0.9 * (len(samples) - 1))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (160, 320, 3), dtype=np.uint8)
    x = torch.rand(1, 3, 66, 200) * 255
    rows = []
    for name in MODELS:
        agent = _agent(name)
        model = agent.model

        def net(model=model, name=name) -> None:
            with torch.inference_mode():
                if name == "chauffeur":
                    model(x.unsqueeze(1).expand(1, model.sequence_length, 3, 66, 200).contiguous())
                else:
                    model(x)

        def call(agent=agent) -> None:
            agent(frame, {"speed": 20.0})

        net_med, net_p90 = _time(net, args.frames)
        agent.reset()
        call_med, call_p90 = _time(call, args.frames)
        size = default_weights_path(name).stat().st_size if default_weights_path(name).is_file() else None
        rows.append((name, count_parameters(model), size, net_med, net_p90, call_med, call_p90))
        print(f"{name}: net {net_med:.2f} ms (p90 {net_p90:.2f}), agent call {call_med:.2f} ms (p90 {call_p90:.2f})")
    load = os.getloadavg()[0]
    lines = [
        "# Driving-model inference (one CPU core)", "",
        "Command: `.venv/bin/python benchmarks/bench_sdc.py --frames " f"{args.frames}`", "",
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores shared with other jobs "
        f"(1-minute load average {load:.1f} at the end of the run), torch {torch.__version__}, "
        "torch.set_num_threads(1).", "",
        "`net`: the network on one 66x200 YUV input (Chauffeur: CNN over all `sequence_length` frames plus the LSTM,",
        "i.e. without the agent's feature cache). `agent call`: the whole per-frame step the simulator pays (crop,",
        "resize, RGB->YUV, network, throttle rule; Chauffeur runs its CNN on the new frame only and the LSTM over",
        "the cached features). Median and 90th percentile in milliseconds.", "",
        "| model | parameters | weights file | net median | net p90 | agent call median | agent call p90 |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, params, size, nm, n9, cm, c9 in rows:
        size_text = f"{size / 2**20:.2f} MiB" if size else "(no default weights)"
        lines.append(f"| {name} | {params:,} | {size_text} | {nm:.2f} ms | {n9:.2f} ms | {cm:.2f} ms | {c9:.2f} ms |")
    RESULTS.write_text("\n".join(lines) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
