"""Benchmark: simulated frames per second for render + step (expert driving), centre camera and all three.

JPEG writing is not included. Writes a Markdown table to benchmarks/results-sim.md (with the command line, the
load average seen, and the machine's CPU count) and prints it.

    .venv/bin/python benchmarks/bench_sim.py [--frames 400] [--conditions nominal,daynight+rain,fog]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

from selforacle.sim import ExpertDriver, Simulator


def measure(track: str, condition: str, cameras: tuple[str, ...], frames: int) -> tuple[float, float]:
    """(wall fps, cpu fps) of `frames` render+step calls after a 30-frame warm-up."""
    sim = Simulator(track, condition, cameras=cameras)
    expert = ExpertDriver(sim.track, seed=0)
    tel = sim.telemetry
    try:
        for _ in range(30):
            _, tel = sim.step(*expert(None, tel))
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(frames):
            _, tel = sim.step(*expert(None, tel))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        sim.close()
    return frames / wall, frames / cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=400)
    parser.add_argument("--tracks", default="lake,jungle,mountain")
    parser.add_argument("--conditions", default="nominal,daynight+rain,fog")
    parser.add_argument("--out", default=str(Path(__file__).with_name("results-sim.md")))
    args = parser.parse_args()
    rows = []
    load_before = os.getloadavg()[0]
    for track in args.tracks.split(","):
        for condition in args.conditions.split(","):
            for cams in (("center",), ("center", "left", "right")):
                wall, cpu = measure(track, condition, cams, args.frames)
                rows.append((track, condition, "+".join(cams), wall, cpu))
                print(f"{track:9s} {condition:14s} {'+'.join(cams):18s} {wall:7.0f} fps wall {cpu:7.0f} fps cpu",
                      flush=True)
    load_after = os.getloadavg()[0]
    command = "python " + " ".join([Path(sys.argv[0]).as_posix(), *sys.argv[1:]])
    lines = [
        "# Simulator benchmark: render + step frames per second",
        "",
        f"Command: `{command}` ({args.frames} frames per row after a 30-frame warm-up; expert driving; "
        "JPEG writing not included).",
        "",
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPU cores, Mesa llvmpipe "
        f"through Panda3D p3headlessgl (no GPU). Load average {load_before:.1f} before and {load_after:.1f} "
        "after: the cores were shared with other engineers' jobs, so wall-clock figures are lower than on an idle "
        "machine; `cpu fps` divides by this process's CPU time (all its threads).",
        "",
        "| track | condition | cameras | wall fps | cpu fps |",
        "|---|---|---|---:|---:|",
    ]
    lines += [f"| {t} | {c} | {k} | {w:.0f} | {p:.0f} |" for t, c, k, w, p in rows]
    centre = [w for _, _, k, w, _ in rows if k == "center"]
    lines += ["", f"Centre camera, all rows: min {min(centre):.0f}, mean {sum(centre) / len(centre):.0f} wall fps "
              "(target >= 150)."]
    text = "\n".join(lines) + "\n"
    tmp = Path(args.out).with_suffix(".md.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, args.out)
    print(text)


if __name__ == "__main__":
    main()
