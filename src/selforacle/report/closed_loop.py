"""The closed-loop section of the study report, rendered from the stored tables: misbehaviours prevented by
healing, its cost, false healing.

Per healing action, monitor and epsilon, one table over driving model, track and condition with totals:
misbehaviour episodes of the open-loop run and of the run with healing, the share prevented, the frames under
healing as a share of the run, the distance per minute against the open-loop run and, on nominal runs, the
healing episodes per 10 minutes of driving (false healing). A plot puts the share prevented against false
healing for each monitor at each epsilon.
"""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from selforacle.report.plots import tradeoff_plot


def _pct(value: float | None) -> str:
    return "n.a." if value is None or not math.isfinite(value) else f"{value:.0%}"


def _num(value: float | None, digits: int = 1) -> str:
    return "n.a." if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


HEAD = ("| model | track | condition | misbehaviours open loop | with healing | prevented | frames under healing "
        "| m/min open loop | m/min with healing | false healing per 10 min |")


def _line(label: tuple[str, str, str], s: dict[str, float], nominal: bool) -> str:
    cells = list(label)
    cells += ["", "", ""] if nominal else [f"{s['open_misbehaviours']:.0f}", f"{s['misbehaviours']:.0f}",
                                           _pct(s["prevented"])]
    cells += [_pct(s["healing_share"]), _num(s["open_distance_per_min"], 0), _num(s["distance_per_min"], 0),
              _num(s["false_per_10min"], 2) if s["nominal_minutes"] > 0 else ""]
    return "| " + " | ".join(cells) + " |"


def table_markdown(table: dict) -> list[str]:
    """One closed-loop table (one action, monitor and epsilon, as stored) with its totals row."""
    lines = [HEAD, "|" + "---|" * 10]
    for row in table["rows"]:
        lines.append(_line((row["model"], row["track"], row["condition"]), row, row["condition"] == "nominal"))
    lines.append(_line(("**total**", "", ""), table["total"], False))
    return lines


def closed_loop_markdown(tables: list[dict], report_dir: Path) -> list[str]:
    """The report's closed-loop section from the stored tables (empty when the study has no closed-loop runs)."""
    if not tables:
        return []
    lines = ["## Closed loop: misbehaviours prevented by self-healing", "",
             "Every grid run driven again with the monitor's online oracle and the healing policy in the loop "
             "(same model, track, condition and seed). Healing lasts for the oracle's alarm episode: from the first "
             "alarm until the labelling's healing period of calm frames later; a restart ends it. *prevented*: "
             "(open loop - with healing) / open loop over the unexpected-condition runs; *frames under healing*: "
             "share of the run's frames in an alarm episode; *m/min*: distance driven per minute of simulated "
             "time; *false healing*: healing episodes per 10 minutes of nominal driving.", ""]
    for table in tables:
        lines += [f"### {table['monitor']}, epsilon {table['epsilon']:g}, healing '{table['action']}'", "",
                  *table_markdown(table), ""]
    pts = pd.DataFrame([{"action": t["action"], "monitor": t["monitor"], "epsilon": t["epsilon"], **t["total"]}
                        for t in tables])
    pts = pts.astype({c: float for c in ("prevented", "false_per_10min", "open_misbehaviours", "misbehaviours")})
    lines += [f"![prevented vs false healing]({tradeoff_plot(pts, report_dir / 'closed_loop.png')})",
              "*Read: each monitor's share of misbehaviours prevented against its false healing per 10 min of "
              "nominal driving, one point per epsilon; higher and further left is better.*", ""]
    return lines + [f"**Best closed loop.** {headline(tables)}"]


def headline(tables: list[dict]) -> str | None:
    """The closed loop in one sentence: the monitor, epsilon and action that prevented the largest share of the
    misbehaviours, with its false healing on nominal runs (None without closed-loop runs)."""
    totals = [(t, t["total"]) for t in tables]
    scored = [(t, s) for t, s in totals if s.get("prevented") is not None and math.isfinite(s["prevented"])]
    if not scored:
        return ("Driven with healing, but the open-loop runs had no misbehaviour to prevent." if totals else None)

    def rank(item: tuple[dict, dict]) -> tuple[float, float]:
        false = item[1].get("false_per_10min")
        return (item[1]["prevented"], -(false if false is not None and math.isfinite(false) else math.inf))

    table, total = max(scored, key=rank)
    false = total.get("false_per_10min")
    return (f"{table['monitor']} at epsilon {table['epsilon']:g} with healing '{table['action']}' prevented "
            f"{_pct(total['prevented'])} of the misbehaviours ({total['open_misbehaviours']:.0f} open loop -> "
            f"{total['misbehaviours']:.0f}), with "
            + (f"{_num(false, 2)} false healing episodes per 10 min of nominal driving."
               if false is not None and math.isfinite(false) else "no nominal run driven with healing."))
