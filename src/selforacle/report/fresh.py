"""The report's section on the fresh roads (`study --test-tracks`): Table 1 under the strict protocol and each
nominal run's alarm rate, with the thresholds and filter k fitted on the training tracks."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from selforacle.report.plots import learning_curve_plot
from selforacle.report.tables import fmt, markdown_rows, protocol_table_markdown

#: A fresh nominal run counts as within its false-alarm budget when at most this share of its frames alarm
#: at epsilon (the share is epsilon itself).
BUDGET_EPSILON = 0.05


def nominal_budget_table(runs: Sequence[Mapping[str, Any]], epsilon: float = BUDGET_EPSILON) -> pd.DataFrame:
    """Per monitor: fresh nominal runs, how many alarm on at most `epsilon` of their frames, their share, the
    highest run's rate."""
    table = pd.DataFrame(list(runs))
    key = f"frame_alarm_rate@{epsilon}"
    if table.empty or key not in table:
        return pd.DataFrame(columns=["monitor", "runs", "within", "share", "highest"])
    rows = []
    for monitor, part in table.groupby("monitor", sort=False):
        rates = pd.to_numeric(part[key], errors="coerce").dropna()
        within = int((rates <= epsilon).sum())
        rows.append({"monitor": monitor, "runs": len(rates), "within": within,
                     "share": within / len(rates) if len(rates) else None,
                     "highest": float(rates.max()) if len(rates) else None})
    return pd.DataFrame(rows)


def fresh_lines(fresh: Mapping[str, Any] | None, report_dir: Path) -> list[str]:
    """The Markdown of the fresh roads' section (nothing without fresh roads); the learning curve's plot is
    written to `report_dir`."""
    if not fresh or not fresh.get("rows"):
        return []
    tracks = ", ".join(fresh["tracks"])
    lines = ["## Fresh roads", "",
             f"Runs of roads that nothing was fitted on ({tracks}): the same driving models and conditions as the "
             "training tracks, every monitor with the thresholds, filter k and (for the supervised kinds) the "
             "learners fitted on the training tracks' runs only. A fresh road's nominal run gives its false-alarm "
             "figure, never a threshold.", "",
             "### Table 1 on the fresh roads, strict protocol", "",
             protocol_table_markdown(list(fresh["rows"]), "strict"), ""]
    budget = nominal_budget_table(fresh.get("nominal_runs") or [])
    if len(budget):
        lines += [f"### Fresh nominal runs within epsilon {BUDGET_EPSILON}", "",
                  f"Nominal runs of the fresh roads whose frames alarm at most {BUDGET_EPSILON:.0%} of the time at "
                  f"epsilon {BUDGET_EPSILON} (report/fresh_nominal_runs.csv has every run).", "",
                  *markdown_rows(["monitor", "runs", "within", "share", "highest run"],
                                 [[str(r.monitor), str(r.runs), str(r.within), fmt(r.share), fmt(r.highest)]
                                  for r in budget.itertuples(index=False)]), ""]
    return lines + learning_curve_lines(pd.DataFrame(fresh.get("learning_curve") or []), report_dir)


def learning_curve_lines(curve: pd.DataFrame, report_dir: Path) -> list[str]:
    """The learning curve as a table and a plot (nothing without one)."""
    if curve.empty:
        return []
    name = learning_curve_plot(curve, report_dir / "learning_curve")
    rows = [[str(int(r.training_tracks)), fmt(r.auc_prc), _interval(r.auc_prc_lo, r.auc_prc_hi),
             _interval(r.auc_prc_road_lo, r.auc_prc_road_hi), fmt(r.auc_roc), str(int(r.anomalous_windows)),
             str(int(r.windows))] for r in curve.itertuples(index=False)]
    return ["### Learning curve of the forecaster on the fresh roads", "",
            "The forecaster of each driving model trained on the first n training tracks (in --tracks order; the "
            "last point, every training track, is the forecaster above), strict protocol over the fresh roads' "
            "weather and light runs, the filter k of the study's forecaster (report/fresh_learning_curve.csv).", "",
            *markdown_rows(["training tracks", "AUC-PRC", "run-level 95% CI", "road-level 95% CI", "AUC-ROC",
                            "anomalous windows", "windows"], rows), "",
            f"![learning curve]({name})",
            "*Fresh-road AUC-PRC against the number of training tracks: bars resample runs, the band resamples "
            "roads.*", ""]


def _interval(lo: Any, hi: Any) -> str:
    return "n.a." if pd.isna(lo) or pd.isna(hi) else f"[{float(lo):.2f}, {float(hi):.2f}]"
