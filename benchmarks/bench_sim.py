"""Benchmark: simulated frames per second for render + step (expert driving), centre camera and all three.

JPEG writing is not included. Writes a Markdown table to benchmarks/results-sim.md (with the command line, the
load average seen, and the machine's CPU count) and prints it.

    .venv/bin/python benchmarks/bench_sim.py [--frames 200] [--repeats 3] [--conditions nominal,daynight+rain,fog]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

from selforacle.sim import ExpertDriver, Simulator

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from benchmarks.common import results_path  # noqa: E402


def measure(track: str, condition: str, cameras: tuple[str, ...], frames: int, repeats: int) -> list[tuple[float, float]]:
    """(wall fps, cpu fps) of `repeats` blocks of `frames` render+step calls, after a 30-frame warm-up."""
    sim = Simulator(track, condition, cameras=cameras)
    expert = ExpertDriver(sim.track, seed=0)
    tel = sim.telemetry
    out = []
    try:
        for _ in range(30):
            _, tel = sim.step(*expert(None, tel))
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(frames):
                _, tel = sim.step(*expert(None, tel))
            out.append((frames / (time.perf_counter() - t0), frames / (time.process_time() - c0)))
    finally:
        sim.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--tracks", default="lake,jungle,mountain")
    parser.add_argument("--conditions", default="nominal,daynight+rain,fog")
    parser.add_argument("--out", default=str(results_path("sim")))
    args = parser.parse_args()
    rows = []
    load_before = os.getloadavg()[0]
    for track in args.tracks.split(","):
        for condition in args.conditions.split(","):
            for cams in (("center",), ("center", "left", "right")):
                runs = measure(track, condition, cams, args.frames, args.repeats)
                walls = sorted(w for w, _ in runs)
                cpu = statistics.median(c for _, c in runs)
                rows.append((track, condition, "+".join(cams), statistics.median(walls), walls[-1], cpu))
                print(f"{track:9s} {condition:14s} {'+'.join(cams):18s} wall median {rows[-1][3]:5.0f} "
                      f"best {walls[-1]:5.0f}  cpu {cpu:5.0f} fps", flush=True)
    load_after = os.getloadavg()[0]
    command = "python " + " ".join([Path(sys.argv[0]).as_posix(), *sys.argv[1:]])
    lines = [
        "# Simulator benchmark: render + step frames per second",
        "",
        f"Command: `{command}` ({args.repeats} blocks of {args.frames} frames per row after a 30-frame warm-up; "
        "expert driving; JPEG writing not included). Wall fps: median and best block; cpu fps: median.",
        "",
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPU cores, Mesa llvmpipe "
        f"through Panda3D p3headlessgl (no GPU). Load average {load_before:.1f} before and {load_after:.1f} "
        "after" + (": the cores were shared with other jobs, so wall-clock figures are lower than on an idle machine"
                   if max(load_before, load_after) > 2.5 else " (no other job was running)")
        + "; `cpu fps` divides by this process's CPU time (all its threads).",
        "",
        "| track | condition | cameras | wall fps (median) | wall fps (best) | cpu fps |",
        "|---|---|---|---:|---:|---:|",
    ]
    lines += [f"| {t} | {c} | {k} | {w:.0f} | {b:.0f} | {p:.0f} |" for t, c, k, w, b, p in rows]
    centre = [r for r in rows if r[2] == "center"]
    lines += ["", f"Centre camera over all rows: median wall fps min {min(r[3] for r in centre):.0f}, mean "
              f"{statistics.mean(r[3] for r in centre):.0f}; best-block wall fps min {min(r[4] for r in centre):.0f}; "
              f"cpu fps min {min(r[5] for r in centre):.0f}, mean {statistics.mean(r[5] for r in centre):.0f} "
              "(target >= 150)."]
    text = "\n".join(lines) + "\n"
    tmp = Path(args.out).with_suffix(".md.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, args.out)
    print(text)


if __name__ == "__main__":
    main()
