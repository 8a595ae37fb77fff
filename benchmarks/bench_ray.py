"""The study's simulations on a real (local) Ray cluster against local worker processes: same runs, same table.

Usage (Ray is optional; with the extra installed):
    .venv/bin/python -m benchmarks.bench_ray [--conditions nominal,fog] [--seconds 20]

Each executor drives the shipped DAVE-2 on lake under the given conditions for `--seconds` simulated seconds in
its own study folder; the script compares the grid tables and every recording's numeric driving-log columns and
writes benchmarks/results-ray.md.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import pandas as pd

from benchmarks.common import write_results


def run_grid_with(executor: str, out: Path, conditions: tuple[str, ...], seconds: float) -> tuple[pd.DataFrame, float]:
    from selforacle.study import Study, StudyConfig

    cfg = StudyConfig(out=out, models=("dave2",), tracks=("lake",), conditions=conditions, laps=1,
                      max_seconds=seconds, workers=2, executor=executor)
    started = time.perf_counter()
    table = Study(cfg, log=lambda text: None).simulate()
    return table, time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--conditions", default="nominal,fog")
    parser.add_argument("--seconds", type=float, default=20.0)
    args = parser.parse_args()
    conditions = tuple(args.conditions.split(","))
    import ray

    with tempfile.TemporaryDirectory() as tmp:
        results = {name: run_grid_with(name, Path(tmp) / name, conditions, args.seconds) for name in ("local", "ray")}
        same_logs = []
        for recording in results["local"][0]["recording"]:
            logs = [pd.read_csv(Path(tmp) / name / "grid" / recording / "driving_log.csv")
                    for name in ("local", "ray")]
            numeric = logs[0].select_dtypes("number").columns
            same_logs.append(bool(logs[0][numeric].equals(logs[1][numeric])))
        tables_equal = results["local"][0].equals(results["ray"][0])
    ray.shutdown()
    body = "\n".join([
        f"Ray {ray.__version__}, a local cluster started by `ray.init()` on this machine (2 cores).",
        "",
        f"DAVE-2 on lake, conditions {', '.join(conditions)}, {args.seconds:.0f} simulated seconds each.",
        "",
        "| executor | wall s (incl. start-up) |",
        "|---|---|",
        *(f"| {name} | {seconds:.1f} |" for name, (_, seconds) in results.items()),
        "",
        f"- grid tables equal: {tables_equal}",
        f"- driving logs equal (numeric columns, per run): {same_logs}",
        "",
        "Grid table (local executor):",
        "",
        "```",
        results["local"][0].to_string(index=False),
        "```",
    ])
    path = write_results("ray", "Study simulations on Ray vs local processes", "python -m benchmarks.bench_ray "
                         f"--conditions {args.conditions} --seconds {args.seconds:g}", body)
    print(body)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
