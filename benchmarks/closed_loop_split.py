"""The driven closed loop of a study folder split into its training tracks and its fresh roads, and per model.

    .venv/bin/python -m benchmarks.closed_loop_split --study DIR [--name closed-loop-generalisation]
        [--monitor FORECASTER] [--by-condition] [--section TITLE] [--note TEXT]

Reads the driven runs each closed-loop point stored (`closed-loop/<action>/<kind>/<epsilon>/<run>`) and the
study's fresh roads (`--test-tracks`, kept as the step `config/test-tracks`), read only; a compacted store
(`selforacle report --save-store`) keeps both. Per point and split: misbehaviours open loop and driven, the
prevented share over the unexpected-condition runs, the share of their frames the fallback drove, and the
healing episodes per 10 minutes of nominal driving, as the study's report counts them over every run. Writes
benchmarks/results-<name>.md.
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from pathlib import Path

import pandas as pd

from benchmarks.common import publish, publish_section, table_body

HEAD = ["monitor", "action", "epsilon", "split", "runs", "misbehaviours open loop -> driven", "safety gain (prevented)",
        "availability cost (handed over)", "false handovers per 10 min", "nominal runs with a false handover"]


def driven_runs(store_path: Path) -> tuple[pd.DataFrame, set[str]]:
    """Every stored closed-loop run (one row each, as the report reads them) and the study's fresh roads."""
    from selforacle.evaluation.closed_loop_results import results
    from selforacle.evaluation.store import ResultsStore

    with ResultsStore(store_path, read_only=True) as store:
        runs = results(store)
        fresh = store.step_info("config/test-tracks") or {}
    return runs, set(fresh.get("tracks", []))


def figures(runs: pd.DataFrame) -> list[str]:
    """The split's figures, in HEAD's order after its first four columns: the report's `summarise` of its runs."""
    from selforacle.evaluation.closed_loop_results import summarise

    total, nominal = summarise(runs), runs[runs["condition"] == "nominal"]
    return [str(len(runs)), f"{total['open_misbehaviours']:.0f} -> {total['misbehaviours']:.0f}",
            "n.a." if math.isnan(total["prevented"]) else f"{total['prevented']:.0%}",
            "n.a." if math.isnan(total["handover_share"]) else f"{total['handover_share']:.0%}",
            "n.a." if math.isnan(total["false_per_10min"]) else f"{total['false_per_10min']:.2f}",
            f"{int((nominal['episodes'] > 0).sum())} of {len(nominal)}"]


def split_rows(runs: pd.DataFrame, fresh: set[str], by_condition: bool = False) -> list[list[str]]:
    """One row per driven point and split: every run, the training tracks (and their named tracks, when generated
    roads are among them), the fresh roads, each model."""
    runs = runs.assign(split=["fresh roads" if t in fresh else "training tracks" for t in runs["track"]])
    rows = []
    for (monitor, action, eps), point in runs.groupby(["monitor", "action", "epsilon"], sort=False):
        parts = [("all runs", point)] + [(s, point[point["split"] == s]) for s in ("training tracks", "fresh roads")
                                         if fresh]
        named = point[(point["split"] == "training tracks") & ~point["track"].str.startswith("road:")]
        if len(named) < (point["split"] == "training tracks").sum():
            parts.append(("training tracks, named (lake, jungle, mountain)", named))
        parts += [(m, point[point["model"] == m]) for m in sorted(point["model"].unique())]
        parts += [(f"{m}, fresh roads", point[(point["model"] == m) & (point["split"] == "fresh roads")])
                  for m in sorted(point["model"].unique())]
        if by_condition:
            parts += [(c, point[point["condition"] == c]) for c in point["condition"].unique()]
        rows += [[monitor, action, f"{eps:g}", name, *figures(part)] for name, part in parts if len(part)]
    return rows


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", required=True, type=Path, help="a study folder (or a kept part) with results.sqlite")
    ap.add_argument("--name", default="closed-loop-split")
    ap.add_argument("--monitor", help="only this driven monitor (display name, e.g. FORECASTER)")
    ap.add_argument("--by-condition", action="store_true", help="a row per condition too")
    ap.add_argument("--section", help="write this section of the results file, keeping its others")
    ap.add_argument("--note", default="", help="a sentence on the folder, after the intro")
    args = ap.parse_args(argv)
    runs, fresh = driven_runs(args.study / "results.sqlite")
    if args.monitor:
        runs = runs[runs["monitor"] == args.monitor]
    if runs.empty:
        raise SystemExit(f"{args.study}: no driven closed-loop runs stored")
    where = (f"split into its training tracks and its fresh roads ({', '.join(sorted(fresh))})" if fresh
             else "over all its runs")
    intro = (f"Driven closed-loop points of the study folder `{args.study}`, {where}. Prevented and handed over: the "
             "unexpected-condition runs; false handovers: healing episodes of the nominal runs per 10 minutes of "
             f"their driving. {args.note}").strip()
    given = list(sys.argv[1:] if argv is None else argv)
    if "--note" in given:  # the note describes the folder; it does not change the figures
        del given[given.index("--note"):given.index("--note") + 2]
    command = "python -m benchmarks.closed_loop_split " + " ".join(shlex.quote(a) for a in given)
    rows = split_rows(runs, fresh, args.by_condition)
    if args.section:
        publish_section(args.name, "The closed loop per split", args.section, command, table_body(intro, HEAD, rows))
    else:
        publish(args.name, "The closed loop on training tracks and fresh roads", command, intro, HEAD, rows)


if __name__ == "__main__":
    main()
