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


def _sae():
    from selforacle.monitors import make
    from selforacle.sim.synthetic import road_frames

    m = make("sae", epochs=1, seed=0)
    m.fit(np.stack([m.preprocess(f) for f in road_frames(200, seed=0)]))
    try:  # the closed loop's runtime where the checkout sets it up; torch before that
        from selforacle.study.online import on_scoring_runtime
    except ImportError:
        return m
    return on_scoring_runtime(m, "auto")


def cost(closed: bool, seconds: float) -> float:
    """CPU milliseconds per frame of one run (closed: with the SAE watching, healing 'handover')."""
    from selforacle.oracle import OnlineOracle
    from selforacle.sdc.agent import load_agent
    from selforacle.sim.runner import run_simulation

    agent = _Clock(load_agent("dave2", runtime="auto"))
    oracle = OnlineOracle(_sae(), 0.05) if closed else None
    with tempfile.TemporaryDirectory() as out:
        summary = run_simulation("lake", "snow", 1, agent, Path(out) / "run", max_seconds=seconds, seed=0,
                                 progress=False, oracle=oracle, healing="handover" if closed else "none",
                                 fallback="expert" if closed else None, images=not closed)
        spent = time.process_time() - agent.started
    return 1000 * spent / int(summary.frames)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds of each run")
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(json.dumps({"open loop": cost(False, args.seconds), "closed loop": cost(True, args.seconds)}))


if __name__ == "__main__":
    main()
