"""The report's section on the fresh roads (`study --test-tracks`): Table 1 under the strict protocol and each
nominal run's alarm rate, with the thresholds and filter k fitted on the training tracks."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import pandas as pd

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


def fresh_lines(fresh: Mapping[str, Any] | None) -> list[str]:
    """The Markdown of the fresh roads' section (nothing without fresh roads)."""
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
    return lines
