"""What healing could prevent with a perfect monitor: an upper bound for the closed loop.

The closed loop with the study's monitors prevents ~12% of the misbehaviours. Is that the monitors' fault (their
alarms follow the weather) or the healing policy's (slowing down does not fix a wrong steering angle)? This drives
the open-loop runs of a finished study again with a *foresight oracle* instead of a monitor: it raises an alarm on
exactly the frames of each open-loop misbehaviour's anomalous window (the `window` frames that end `reaction`
frames before the misbehaviour starts, the frames the evaluation counts as positives) and nowhere else, and the
healing policy acts on its episodes (`selforacle.alarms.Episodes`, the same rule as the online oracle). A run is
identical to its open-loop run until the first alarm (same seed; the benchmark checks it). After the first
healing the car falls behind its open-loop self, so later alarms come at the open-loop run's frame numbers, not
its positions; the bound is exact for a run's first misbehaviour and approximate after it.

Run: .venv/bin/python -m benchmarks.bench_healing_bound --study DIR [--models dave2] [--actions slow,stop]
     [--workers 2] [--lead 0]
Nominal runs have no misbehaviour, so the foresight oracle never alarms there: no false healing by construction;
they are not driven.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from benchmarks.common import write_results
from selforacle.study.healing_bound import ForesightOracle, foresight_alarms


def _drive(args: tuple) -> dict[str, Any]:
    """Worker: one open-loop run driven again with the foresight oracle and `action`."""
    import torch

    from selforacle.data.recordings import frame_rate, read_log
    from selforacle.study import grid
    from selforacle.study.closed_loop import distance_m

    open_dir, info, action, laps, seed, window, reaction, healing, lead, through = args
    torch.set_num_threads(1)
    open_log = read_log(Path(open_dir))
    m = pd.to_numeric(open_log["misbehaviour"], errors="coerce").fillna(0).to_numpy() > 0
    schedule = foresight_alarms(m, window, reaction + lead, through=through)
    out = Path(tempfile.mkdtemp(prefix="bound-"))
    try:
        started = time.perf_counter()
        grid.drive(grid.load_agent(info["model"]), info["track"], info["condition"], info["direction"], laps,
                   out / "run", seed=seed, oracle=ForesightOracle(schedule, healing), healing=action)
        log = read_log(out / "run")
        obes, crashes = grid.count_episodes(log)
        first = int(np.argmax(schedule)) if schedule.any() else len(open_log)
        n = min(first, len(log), len(open_log))
        same = bool(np.allclose(pd.to_numeric(log["cte"]).to_numpy()[:n],
                                pd.to_numeric(open_log["cte"]).to_numpy()[:n]))
        fps, open_fps = frame_rate(log), frame_rate(open_log)
        healing_col = pd.to_numeric(log.get("healing", pd.Series(0, index=log.index)), errors="coerce").fillna(0)
        return {"run": Path(open_dir).name, "action": action, "open": int(info["obes"]) + int(info["crashes"]),
                "healed": obes + crashes, "alarm_frames": int(schedule.sum()), "frames": len(log),
                "healing_share": float((healing_col > 0).mean()), "same_until_first_alarm": same,
                "m_per_min": distance_m(log, fps) / (len(log) / fps / 60),
                "open_m_per_min": distance_m(open_log, open_fps) / (len(open_log) / open_fps / 60),
                "wall_s": round(time.perf_counter() - started, 1)}
    finally:
        shutil.rmtree(out, ignore_errors=True)


def table(rows: list[dict[str, Any]]) -> str:
    """Markdown per action: each driven run (all had a misbehaviour open loop) and the total."""
    df = pd.DataFrame(rows).sort_values(["action", "run"])
    lines = []
    for action, part in df.groupby("action", sort=False):
        o, h = int(part["open"].sum()), int(part["healed"].sum())
        lines += [f"### `{action}`: {o} -> {h} misbehaviours, {1 - h / o:.0%} prevented",
                  "", "| run | open loop | healed | prevented | frames under healing | m/min healed (open) | "
                  "identical until first alarm |", "|---|---|---|---|---|---|---|"]
        for r in part.itertuples():
            lines.append(f"| {r.run} | {r.open} | {r.healed} | {1 - r.healed / r.open:.0%} | {r.healing_share:.0%} | "
                         f"{r.m_per_min:.0f} ({r.open_m_per_min:.0f}) | {'yes' if r.same_until_first_alarm else 'no'} |")
        lines += [f"| **total** | **{o}** | **{h}** | **{1 - h / o:.0%}** | "
                  f"{(part['healing_share'] * part['frames']).sum() / part['frames'].sum():.0%} | | |", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", type=Path, required=True, help="A finished study folder (grid/recordings).")
    ap.add_argument("--models", default="dave2", help="Driving models whose runs are driven (comma-separated).")
    ap.add_argument("--actions", default="slow,stop", help="Healing actions (comma-separated).")
    ap.add_argument("--workers", type=int, default=2, help="Worker processes.")
    ap.add_argument("--lead", type=int, default=0, help="Extra frames of warning before the anomalous window.")
    ap.add_argument("--through", action="store_true",
                    help="Alarm from the anomalous window until the misbehaviour would start (not the window only).")
    ap.add_argument("--name", default="healing-bound", help="Results file benchmarks/results-<name>.md.")
    args = ap.parse_args(argv)
    from selforacle.study.config import StudyConfig

    cfg = StudyConfig(out=args.study)
    models = set(args.models.split(","))
    jobs = []
    for run_json in sorted((args.study / "grid" / "recordings").glob("*/run.json")):
        info = json.loads(run_json.read_text())
        if info["model"] in models and info["condition"] != "nominal" and info["obes"] + info["crashes"] > 0:
            for action in args.actions.split(","):
                jobs.append((str(run_json.parent), info, action, info["laps"], cfg.seed, cfg.window, cfg.reaction,
                             cfg.healing, args.lead, args.through))
    if not jobs:
        raise SystemExit(f"{args.study}: no open-loop run of {args.models} with a misbehaviour")
    started = time.perf_counter()
    rows = []
    with ProcessPoolExecutor(args.workers) as pool:
        for i, row in enumerate(pool.map(_drive, jobs), 1):
            rows.append(row)
            print(f"[{i}/{len(jobs)}] {row['action']} {row['run']}: {row['open']} -> {row['healed']}", flush=True)
    wall = time.perf_counter() - started
    body = (__doc__.split("\n\n", 1)[1].split("Run:")[0].strip() + "\n\n"
            f"{len(jobs)} runs in {wall / 60:.1f} min with {args.workers} workers; window {cfg.window}, reaction "
            f"{cfg.reaction} + lead {args.lead}{', alarms through to the misbehaviour' if args.through else ''}, healing {cfg.healing} frames (12 fps).\n\n" + table(rows))
    cmd = (f"python -m benchmarks.bench_healing_bound --study {args.study} --models {args.models} "
           f"--actions {args.actions} --workers {args.workers} --lead {args.lead}{' --through' if args.through else ''}")
    print(write_results(args.name, "Closed loop with a perfect monitor (upper bound)", cmd, body))


if __name__ == "__main__":
    main()
