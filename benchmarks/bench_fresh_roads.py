"""Do the driving models drive roads they never saw? Nominal laps on fresh roads and on the named tracks.

    .venv/bin/python -m benchmarks.bench_fresh_roads [--weights DIR] [--roads 10] [--laps 1] [--workers 2]
                                                     [--section NAME]

Each model (DIR/<model>.pt, default: the shipped weights) drives `--laps` nominal laps, rendered, on `--roads`
fresh roads and on the three named tracks in both directions. The fresh roads' seeds are drawn by
`fresh_road_seeds` (numpy's default_rng(FRESH_SEED), above the training roads of
benchmarks/train_default_models.py), so no seed was trained on. A lap is clean without an OBE or a crash. The
expert's check (`--expert`) drives full laps on `--expert-roads` roads both ways, headless. Results go to
benchmarks/results-fresh-roads.md, one section per `--section` (e.g. the shipped models against retrained ones).
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from benchmarks.common import publish_section

MODELS = ("dave2", "epoch", "chauffeur")
#: Seed of the draw of the fresh roads' seeds (stated in every result).
FRESH_SEED = 2026
#: Fresh seeds are drawn above this (the training roads are road:1-9).
FRESH_FLOOR = 1000


def fresh_road_seeds(count: int, seed: int = FRESH_SEED) -> list[int]:
    """`count` distinct road seeds drawn from default_rng(seed) in [FRESH_FLOOR, 2^31)."""
    rng = np.random.default_rng(seed)
    seeds: list[int] = []
    while len(seeds) < count:
        s = int(rng.integers(FRESH_FLOOR, 2**31))
        if s not in seeds:
            seeds.append(s)
    return seeds


def drive_laps(agent: str, track: str, direction: str, laps: int) -> dict:
    """One run of `laps` nominal laps (nothing recorded): its misbehaviours and laps."""
    from selforacle.sim.runner import run_simulation

    s = run_simulation(track, "nominal", laps, agent, None, direction=direction, progress=False, seed=0)
    return {"track": track, "direction": direction, "laps": s.laps, "obes": s.obes, "crashes": s.crashes,
            "frames": s.frames, "wall_s": s.wall_seconds}


def expert_laps(track: str, direction: str) -> dict:
    """A full headless lap of the expert."""
    from selforacle.sim.expert import ExpertDriver
    from selforacle.sim.simulator import Simulator

    sim = Simulator(track, "nominal", direction, render=False)
    expert, tel = ExpertDriver(sim.track, seed=0), sim.telemetry
    while sim.progress < sim.track.length and sim.time_s < 600:
        tel = sim.advance(*expert(None, tel))
    return {"track": track, "direction": direction, "obes": sim.obes, "crashes": sim.crashes}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", type=Path, default=None, help="folder of <model>.pt (default: the shipped)")
    parser.add_argument("--models", default=",".join(MODELS))
    parser.add_argument("--roads", type=int, default=10)
    parser.add_argument("--laps", type=int, default=1)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--named", action=argparse.BooleanOptionalAction, default=True,
                        help="also the named tracks, both directions")
    parser.add_argument("--expert", action="store_true", help="only the expert's headless check")
    parser.add_argument("--expert-roads", type=int, default=120)
    parser.add_argument("--section", default=None)
    args = parser.parse_args()
    command = "python -m benchmarks.bench_fresh_roads " + " ".join(
        f"{k} {v}" for k, v in (("--weights", args.weights and "DIR"), ("--roads", args.roads), ("--laps", args.laps),
                                ("--models", args.models)) if v) + ("" if args.named else " --no-named")
    started = time.perf_counter()
    if args.expert:
        jobs = [(f"road:{s}", d) for s in range(args.expert_roads) for d in ("normal", "reverse")]
        with ProcessPoolExecutor(args.workers) as pool:
            rows = list(pool.map(expert_laps, *zip(*jobs, strict=True)))
        bad = [r for r in rows if r["obes"] or r["crashes"]]
        publish_section("fresh-roads", "Driving on fresh roads", args.section or "the expert",
                        f"python -m benchmarks.bench_fresh_roads --expert --expert-roads {args.expert_roads}",
                        f"The expert (pure pursuit, human-like noise, edge recoveries) drove one full lap of road:0 "
                        f"to road:{args.expert_roads - 1} in both directions, headless: {len(rows)} laps, "
                        f"{len(bad)} with a misbehaviour ({time.perf_counter() - started:.0f} s on {args.workers} "
                        "workers).")
        return
    seeds = fresh_road_seeds(args.roads)
    roads = [f"road:{s}" for s in seeds]
    named = [(t, d) for t in ("lake", "jungle", "mountain") for d in ("normal", "reverse")] if args.named else []
    body_rows, jobs, meta = [], [], []
    for model in args.models.split(","):
        agent = str(args.weights / f"{model}.pt") if args.weights else model
        for road in roads:
            jobs.append((agent, road, "normal", args.laps))
            meta.append((model, "fresh"))
        for track, direction in named:
            jobs.append((agent, track, direction, args.laps))
            meta.append((model, "named"))
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(drive_laps, *zip(*jobs, strict=True)))
    for r, (model, group) in zip(results, meta, strict=True):  # every run, before anything can fail
        print(json.dumps({"model": model, "group": group, **r}), flush=True)
    for model in args.models.split(","):
        for group in ("fresh", "named"):
            mine = [r for r, (m, g) in zip(results, meta, strict=True) if m == model and g == group]
            if not mine:
                continue
            clean = sum(1 for r in mine if not (r["obes"] or r["crashes"]))
            worst = ", ".join(f"{r['track']}{'' if r['direction'] == 'normal' else ' reverse'} "
                              f"({r['obes']} OBE, {r['crashes']} crash)" for r in mine if r["obes"] or r["crashes"])
            body_rows.append([model, "fresh roads" if group == "fresh" else "named tracks, both ways",
                              str(len(mine)), str(clean), f"{clean / len(mine):.0%}", worst or "none"])
    from selforacle.report.tables import markdown_rows

    intro = (f"Nominal runs of {args.laps} lap(s) each, rendered; the driving models "
             f"{'of ' + str(args.weights.name) if args.weights else 'shipped with the package'}. Fresh roads: "
             f"{', '.join(roads)} (seeds drawn by default_rng({FRESH_SEED}) above {FRESH_FLOOR}; the models' training "
             f"roads are road:1-9). A run is clean without an OBE or a crash. Wall time "
             f"{time.perf_counter() - started:.0f} s on {args.workers} workers.")
    table = markdown_rows(["model", "tracks", "runs", "clean", "clean share", "runs with a misbehaviour"], body_rows)
    publish_section("fresh-roads", "Driving on fresh roads", args.section or "driving models", command,
                    intro + "\n\n" + "\n".join(table))


if __name__ == "__main__":
    main()
