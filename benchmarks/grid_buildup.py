"""Does each misbehaviour follow a gradual build-up of its condition? Checked on a grid's recordings.

Usage: .venv/bin/python -m benchmarks.grid_buildup GRID_DIR/recordings [--before 5] [--out FILE.md]

For every misbehaviour episode (a run of consecutive misbehaviour frames) of a non-nominal run, it reads the
recorded condition `intensity` (weather intensity in [0, 1]; for plain daynight 1 - daylight) at the onset and
`--before` seconds earlier, and the largest frame-to-frame change of the intensity over those seconds. A gradual
build-up means: no jump (the largest step is small), and the condition is up at the onset. Episodes within the
first `--before` seconds of a run, or right after a restart, are counted but have no "before" value.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from selforacle.data.recordings import frame_rate
from selforacle.evaluation.labelling import episodes


def episode_rows(recordings: Path, before_s: float) -> pd.DataFrame:
    rows = []
    for log_path in sorted(recordings.glob("*/driving_log.csv")):
        log = pd.read_csv(log_path)
        condition = str(log["condition"].iloc[0])
        if condition == "nominal":
            continue
        lag = int(round(before_s * frame_rate(log)))
        intensity = log["intensity"].to_numpy(dtype=float)
        for start in episodes(log["misbehaviour"].to_numpy(dtype=int))[0]:
            prior = intensity[max(0, start - lag):start + 1]
            rows.append({
                "run": log_path.parent.name, "model": log_path.parent.name.split("-")[0], "condition": condition,
                "onset_s": float(log["time_s"].iloc[start]), "intensity_onset": float(intensity[start]),
                "intensity_before": float(intensity[start - lag]) if start >= lag else np.nan,
                "max_step": float(np.abs(np.diff(prior)).max()) if len(prior) > 1 else np.nan,
            })
    return pd.DataFrame(rows)


def summary(df: pd.DataFrame) -> pd.DataFrame:
    grouped = df.groupby("condition")
    return pd.DataFrame({
        "episodes": grouped.size(),
        "median intensity at onset": grouped["intensity_onset"].median().round(2),
        "median intensity before": grouped["intensity_before"].median().round(2),
        "onset intensity >= 0.5": grouped["intensity_onset"].apply(lambda s: f"{(s >= 0.5).mean():.0%}"),
        "largest frame-to-frame step": grouped["max_step"].max().round(4),
    })


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recordings", type=Path)
    parser.add_argument("--before", type=float, default=5.0, help="seconds before the onset")
    parser.add_argument("--out", type=Path, default=None, help="also write the table (Markdown) here")
    args = parser.parse_args()
    df = episode_rows(args.recordings, args.before)
    if df.empty:
        raise SystemExit(f"no misbehaviour episodes in non-nominal runs under {args.recordings}")
    table = summary(df)
    lines = ["| condition | " + " | ".join(table.columns) + " |", "|---|" + "---|" * len(table.columns)]
    lines += [f"| {c} | " + " | ".join(str(v) for v in row) + " |" for c, row in table.iterrows()]
    total = (f"{len(df)} episodes; onset intensity >= 0.5 in {(df['intensity_onset'] >= 0.5).mean():.0%}; "
             f"intensity {args.before:g} s before the onset lower than at the onset in "
             f"{(df['intensity_before'] < df['intensity_onset']).mean():.0%}; largest frame-to-frame intensity "
             f"step before any onset {df['max_step'].max():.4f}")
    first = df.sort_values("onset_s").groupby("run").head(1)
    total += (f"\n\nFirst episode of each of the {len(first)} runs with one: onset after a median "
              f"{first['onset_s'].median():.0f} s (min {first['onset_s'].min():.0f} s) of the condition ramping up "
              f"from 0, at a median intensity {first['intensity_onset'].median():.2f} "
              f"(min {first['intensity_onset'].min():.2f})")
    text = "\n".join(lines) + "\n\n" + total + "\n"
    print(text)
    if args.out:
        from selforacle.fileio import atomic_write_text

        atomic_write_text(args.out, text)


if __name__ == "__main__":
    main()
