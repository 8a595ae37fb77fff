"""Stressor runs of a finished study: misbehaviours per driving model and stressor, and each monitor's strict and
nominal-protocol AUCs with 95% intervals on them (the report's "no visual change" scope), beside the weather
total. Reads the study folder only.

    python -m benchmarks.stressor_study --study DIR
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import pandas as pd

from benchmarks.common import write_results
from selforacle.report.summary import chance
from selforacle.report.tables import markdown_rows
from selforacle.sim.conditions import STRESSOR_GROUP, STRESSOR_MAX, STRESSORS

#: The maxima tried before the study's, each in probe laps of one model (the text of results-stressors.md).
PROBES = """Maxima tried, one probe lap each (`sim run`-equivalent runs with the stressor's maximum patched, onnx runtime):

| stressor maximum | grip limit | model, track | misbehaviours in the lap |
|---|---|---|---|
| speed +60% | none | DAVE-2, Epoch on mountain | 0, 0 |
| speed +100%, +150% | none | DAVE-2 on mountain | 0, 0 |
| speed +60% | 1 g | DAVE-2 on mountain, jungle, lake | 1, 0, 0 |
| speed +100% | 1 g | DAVE-2 on mountain; Epoch on jungle | 1, 0 |
| speed +150% | 1 g | DAVE-2 on mountain; Chauffeur on jungle | 1, 1 |
| delay 0.3 s, 0.6 s | - | DAVE-2 on mountain | 0, 0 |
| delay 1.0 s | - | Epoch on mountain | 2 (1,500 frames) |
| delay 1.2 s | - | DAVE-2 on mountain; on jungle | 4, 4 (1,500 frames) |
| delay 1.5 s | - | DAVE-2 on jungle | 6 (1,500 frames) |

The study uses speed +100% (with the tyres' 1 g grip, which nominal driving at 30 mph never reaches: at most
7.2 m/s^2 in a DAVE-2 lap of mountain) and delay 1.5 s."""


def _ci(row: pd.Series, protocol: str, key: str) -> str:
    value = row.get(f"{protocol}/{key}")
    if value is None or not isinstance(value, float) or math.isnan(value):
        return "n.a."
    lo, hi = row.get(f"{protocol}/{key}_lo"), row.get(f"{protocol}/{key}_hi")
    if lo is None or (isinstance(lo, float) and math.isnan(lo)):
        return f"{value:.3f}"
    return f"{value:.3f} [{lo:.2f}, {hi:.2f}]"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", required=True, type=Path, help="a finished study folder (read only)")
    args = parser.parse_args(argv)
    grid = pd.read_csv(args.study / "grid" / "grid.csv")
    stressed = grid[grid["condition"].isin(STRESSORS)]
    if stressed.empty:
        raise SystemExit(f"{args.study}: no stressor runs (run the study with --stressors speed,delay)")
    counts = stressed.pivot_table(index="model", columns="condition", values="misbehaviours", aggfunc="sum",
                                  fill_value=0)
    rows = [[model, *(str(int(counts.loc[model].get(s, 0))) for s in STRESSORS), str(int(counts.loc[model].sum()))]
            for model in counts.index]
    rows.append(["total", *(str(int(counts[s].sum())) if s in counts else "0" for s in STRESSORS),
                 str(int(counts.values.sum()))])
    weather = grid[~grid["condition"].isin((*STRESSORS, "nominal"))]
    lines = [f"Study folder: `{args.study}`; {len(stressed)} stressor runs of {stressed['laps'].iloc[0]} laps, "
             f"{int(stressed['frames'].sum())} frames. Maxima: speed +{STRESSOR_MAX['speed']:.0%} ground speed, "
             f"delay {STRESSOR_MAX['delay']:g} s.", "", "## Misbehaviours per driving model and stressor", ""]
    lines += markdown_rows(["model", *STRESSORS, "total"], rows)
    lines += ["", f"For comparison the {len(weather)} weather and light runs had {int(weather['misbehaviours'].sum())}."]
    table1 = pd.read_csv(args.study / "report" / "table1.csv")
    body = []
    for monitor, part in table1.groupby("monitor", sort=False):
        by = part.set_index("scope")
        if STRESSOR_GROUP not in by.index:
            continue
        s, t = by.loc[STRESSOR_GROUP], by.loc["total"]
        body.append([monitor, _ci(s, "strict", "auc_prc"), f"{chance(s.to_dict(), 'strict'):.3f}",
                     _ci(s, "strict", "auc_roc"), _ci(s, "nominal", "auc_roc"), _ci(t, "strict", "auc_prc"),
                     f"{chance(t.to_dict(), 'strict'):.3f}", _ci(t, "strict", "auc_roc")])
    lines += ["", f"## Monitors on the stressor runs ({STRESSOR_GROUP}) against the weather total", "",
              "Strict AUC-PRC and AUC-ROC over every window of the stressor runs, nominal-protocol AUC-ROC (negatives "
              "from the nominal runs), 95% bootstrap intervals over runs; the last two columns are the same monitor's "
              "strict figures over the weather and light runs. Chance is the AUC-PRC of chance, the anomalous share of "
              "the monitor's windows (each monitor's filter k sets how many windows it scores).", ""]
    lines += markdown_rows(["monitor", "strict AUC-PRC", "chance", "strict AUC-ROC", "nominal AUC-ROC",
                            "weather strict AUC-PRC", "chance", "weather strict AUC-ROC"], body)
    lines += ["", PROBES]
    path = write_results("stressors", "Stressors: failures without a change of the image",
                         f"python -m benchmarks.stressor_study --study {args.study}", "\n".join(lines))
    print("\n".join(lines))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
