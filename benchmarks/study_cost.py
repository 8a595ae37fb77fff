"""Each monitor's share of a finished study's scoring time, re-measured on a sample of its recordings.

Usage: .venv/bin/python -m benchmarks.study_cost STUDY_DIR [--runs 6]

Studies run before per-monitor costs were recorded (`cost/...` steps) store only the scoring step's total. This
script decodes and scores every `--runs`-th recording again with every monitor of the study, times the decode
(once per preprocessing, split between the monitors that share it) and each monitor's scoring, and gives each
monitor's fraction of that work. The fractions are ratios measured on the same machine at the same time, so
they hold even when other jobs share the cores; multiplied by the study's stored scoring time they give each
monitor's seconds.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from selforacle.data.recordings import load_frames, read_recording
from selforacle.evaluation.store import ResultsStore
from selforacle.monitors import load_monitor
from selforacle.monitors.registry import display_name_of
from selforacle.study.orchestrator import preprocessing_groups


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("study", type=Path)
    parser.add_argument("--runs", type=int, default=6, help="recordings sampled (evenly over the grid)")
    args = parser.parse_args()
    monitors = {p.stem: load_monitor(p) for p in sorted((args.study / "monitors").glob("*.pt"))}
    recordings = sorted(p for p in (args.study / "grid" / "recordings").iterdir() if (p / "run.json").is_file())
    sample = recordings[:: max(1, len(recordings) // args.runs)][: args.runs]
    seconds = {kind: 0.0 for kind in monitors}
    frames = 0
    for folder in sample:
        rec = read_recording(folder)
        frames += len(rec)
        for kinds in preprocessing_groups(monitors):
            started = time.perf_counter()
            prepared, _, _ = load_frames(rec, transform=monitors[kinds[0]].preprocess)
            decode = (time.perf_counter() - started) / len(kinds)
            for kind in kinds:
                started = time.perf_counter()
                monitors[kind].score(prepared)
                seconds[kind] += decode + time.perf_counter() - started
        print(f"{folder.name}: {len(rec)} frames", flush=True)
    total = sum(seconds.values())
    stored = (ResultsStore(args.study / "results.sqlite").step_info("time/scoring") or {}).get("seconds")
    print(f"\n{len(sample)} recordings, {frames} frames\n")
    print("| monitor | ms per recorded frame (decode share + scoring) | share of scoring | est. seconds of the study's scoring |")
    print("|---|---|---|---|")
    for kind, s in seconds.items():
        estimate = f"{stored * s / total:.0f}" if stored else "n/a"
        print(f"| {display_name_of(monitors[kind])} | {1000 * s / frames:.2f} | {s / total:.1%} | {estimate} |")


if __name__ == "__main__":
    main()
