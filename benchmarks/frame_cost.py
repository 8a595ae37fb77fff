"""CPU per frame of one open-loop grid run and one closed-loop run (SAE, handover), as a study worker drives them.

    PYTHONPATH=TREE/src python benchmarks/frame_cost.py [--seconds 60]

Run as a file with a checkout's `src` first on PYTHONPATH, it measures that checkout's code (bench_study runs it
at the baseline commit and at HEAD): one process, one torch thread, the driving network on onnxruntime where the
checkout's study puts it ('auto'), the closed loop's SAE on the runtime that checkout's study closed loop uses.
Each run's CPU time (`time.process_time`, all threads) from its first frame to its last, per frame; the start-up
(loading, exports) is left out, since a study worker pays it once for many runs. Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

#: Where a study runs its networks by default (`study --runtime auto`: onnxruntime where it imports).
RUNTIME = "auto"


class _Clock:
    """An agent wrapper that starts the clock at the first frame it is asked to drive."""

    def __init__(self, agent) -> None:
        self.agent, self.started = agent, None

    def __call__(self, frame, telemetry):
        if self.started is None:
            self.started = time.process_time()
        return self.agent(frame, telemetry)

    def __getattr__(self, name):
        return getattr(self.agent, name)


def sae_monitor(seed: int = 0):
    """A small SAE fitted on synthetic road frames: the online oracle's cost does not depend on what it learnt."""
    from selforacle.monitors import make
    from selforacle.sim.synthetic import road_frames

    m = make("sae", epochs=1, seed=seed)
    return m.fit(np.stack([m.preprocess(f) for f in road_frames(200, seed=seed)]))


def drive_run(agent, track: str, condition: str, seconds: float, monitor, out: Path) -> int:
    """Drive one run as a study worker does and return its frame count: with `monitor`, the closed loop
    (healing 'handover', the driving log only), the monitor on the runtime the checkout's closed loop sets up
    (torch before it did); without, a grid run with its images."""
    from selforacle.oracle import OnlineOracle
    from selforacle.sim.runner import run_simulation

    oracle = None
    if monitor is not None:
        try:
            from selforacle.study.online import on_scoring_runtime
        except ImportError:
            pass
        else:
            monitor = on_scoring_runtime(monitor, RUNTIME)
        oracle = OnlineOracle(monitor, 0.05)
    closed = oracle is not None
    summary = run_simulation(track, condition, 1, agent, out, max_seconds=seconds, seed=0, progress=False,
                             oracle=oracle, healing="handover" if closed else "none",
                             fallback="expert" if closed else None, images=not closed)
    return int(summary.frames)


def cost(closed: bool, seconds: float) -> float:
    """CPU milliseconds per frame of one run (closed: with the SAE watching, healing 'handover')."""
    from selforacle.sdc.agent import load_agent

    agent = _Clock(load_agent("dave2", runtime=RUNTIME))
    with tempfile.TemporaryDirectory() as out:
        frames = drive_run(agent, "lake", "snow", seconds, sae_monitor() if closed else None, Path(out) / "run")
        spent = time.process_time() - agent.started
    return 1000 * spent / frames


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds of each run")
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(json.dumps({"open loop": cost(False, args.seconds), "closed loop": cost(True, args.seconds)}))


if __name__ == "__main__":
    main()
