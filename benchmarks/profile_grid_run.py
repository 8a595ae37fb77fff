"""Where a study simulation's time goes: process CPU per frame of one grid run, split by stage (cProfile).

Run: .venv/bin/python -m benchmarks.profile_grid_run [--models dave2,epoch,chauffeur] [--seconds 60]
One torch thread, lake snow, one lap capped at `--seconds` of simulated time; prints per-frame CPU milliseconds
of the driving model (`Controller.step`), rendering with the weather (`Simulator.observe`) and the recording
(`SimRecorder.write`), cumulative times from cProfile with `time.process_time` as its timer.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import tempfile
import time
from pathlib import Path

import torch

STAGES = {"driving model": ("control.py", "step"), "render + weather": ("simulator.py", "observe"),
          "recording": ("recorder.py", "write")}


def profile(model: str, seconds: float) -> dict[str, float]:
    from selforacle.study import grid

    agent = grid.load_agent(model)
    with tempfile.TemporaryDirectory() as out:
        prof = cProfile.Profile(timer=time.process_time)
        prof.enable()
        summary = grid.drive(agent, "lake", "snow", "normal", 1, Path(out) / "run", max_seconds=seconds, seed=0)
        prof.disable()
    stats = pstats.Stats(prof).stats  # type: ignore[attr-defined]
    frames = int(summary["frames"])
    row = {"total": sum(v[2] for v in stats.values()) / frames * 1000}
    for stage, (file, func) in STAGES.items():
        row[stage] = 1000 * sum(v[3] for (f, _, fn), v in stats.items() if f.endswith(file) and fn == func) / frames
    return row


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="dave2,epoch,chauffeur", help="Driving models (comma-separated).")
    ap.add_argument("--seconds", type=float, default=60.0, help="Simulated seconds per run.")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    for model in args.models.split(","):
        row = profile(model, args.seconds)
        print(model, ", ".join(f"{k} {v:.1f} ms" for k, v in row.items()), flush=True)


if __name__ == "__main__":
    main()
