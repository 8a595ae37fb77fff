"""The closed-loop section of the study report: misbehaviours prevented by healing, its cost, false healing.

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

from selforacle.evaluation.closed_loop_results import results

#: The goal of issue 13: at epsilon 0.05 with 'slow', this share prevented at most this false healing.
GOAL_PREVENTED, GOAL_FALSE_PER_10MIN = 0.5, 1.0


def _share(num: float, den: float) -> float:
    return num / den if den else math.nan


def _pct(value: float) -> str:
    return "n.a." if value is None or not math.isfinite(value) else f"{value:.0%}"


def _num(value: float, digits: int = 1) -> str:
    return "n.a." if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def summarise(rows: pd.DataFrame) -> dict[str, float]:
    """Totals of some closed-loop runs: misbehaviours, share prevented, healing share, distance per minute, false
    healing per 10 minutes of the nominal ones among them."""
    unexpected, nominal = rows[rows["condition"] != "nominal"], rows[rows["condition"] == "nominal"]
    open_mis, healed = float(unexpected["open_misbehaviours"].sum()), float(unexpected["misbehaviours"].sum())
    open_minutes = float((rows["open_frames"] / rows["fps"]).sum() / 60.0)
    return {
        "open_misbehaviours": open_mis, "misbehaviours": healed, "prevented": _share(open_mis - healed, open_mis),
        "healing_share": _share(float(rows["healing_frames"].sum()), float(rows["frames"].sum())),
        "distance_per_min": _share(float(rows["distance_m"].sum()), float(rows["minutes"].sum())),
        "open_distance_per_min": _share(float(rows["open_distance_m"].sum()), open_minutes),
        "false_per_10min": _share(10.0 * float(nominal["episodes"].sum()), float(nominal["minutes"].sum())),
        "nominal_minutes": float(nominal["minutes"].sum()),
    }


HEAD = ("| model | track | condition | misbehaviours open loop | with healing | prevented | frames under healing "
        "| m/min open loop | m/min with healing | false healing per 10 min |")


def _line(label: tuple[str, str, str], s: dict[str, float], nominal: bool) -> str:
    cells = list(label)
    cells += ["", "", ""] if nominal else [f"{s['open_misbehaviours']:.0f}", f"{s['misbehaviours']:.0f}",
                                           _pct(s["prevented"])]
    cells += [_pct(s["healing_share"]), _num(s["open_distance_per_min"], 0), _num(s["distance_per_min"], 0),
              _num(s["false_per_10min"], 2) if s["nominal_minutes"] > 0 else ""]
    return "| " + " | ".join(cells) + " |"


def table_markdown(rows: pd.DataFrame) -> list[str]:
    """One closed-loop table (one action, monitor and epsilon) with a totals row."""
    lines = [HEAD, "|" + "---|" * 10]
    for (model, track, condition), part in rows.groupby(["model", "track", "condition"], sort=False):
        lines.append(_line((model, track, condition), summarise(part), condition == "nominal"))
    lines.append(_line(("**total**", "", ""), summarise(rows), False))
    return lines


def tradeoff_plot(points: pd.DataFrame, path: Path) -> str:
    """Share of misbehaviours prevented against false healing per 10 minutes, one line per monitor."""
    from selforacle.evaluation.plots import plt, save

    fig, ax = plt.subplots(figsize=(6, 4))
    for (action, monitor), part in points.groupby(["action", "monitor"], sort=False):
        part = part.sort_values("epsilon")
        ax.plot(part["false_per_10min"], 100 * part["prevented"], marker="o", label=f"{monitor} ({action})")
        for r in part.itertuples(index=False):
            ax.annotate(f"eps {r.epsilon:g}", (r.false_per_10min, 100 * r.prevented), fontsize=7)
    ax.set_xlabel("false healing per 10 min of nominal driving")
    ax.set_ylabel("misbehaviours prevented [%]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, path)


def closed_loop_markdown(store, report_dir: Path) -> list[str]:
    """The report's closed-loop section (empty when the study has no closed-loop runs)."""
    df = results(store)
    if df.empty:
        return []
    lines = ["## Closed loop: misbehaviours prevented by self-healing", "",
             "Every grid run driven again with the monitor's online oracle and the healing policy in the loop "
             "(same model, track, condition and seed). Healing lasts for the oracle's alarm episode: from the first "
             "alarm until the labelling's healing period of calm frames later; a restart ends it. *prevented*: "
             "(open loop - with healing) / open loop over the unexpected-condition runs; *frames under healing*: "
             "share of the run's frames in an alarm episode; *m/min*: distance driven per minute of simulated "
             "time; *false healing*: healing episodes per 10 minutes of nominal driving.", ""]
    points = []
    for (action, monitor, eps), part in df.groupby(["action", "monitor", "epsilon"], sort=False):
        lines += [f"### {monitor}, epsilon {eps:g}, healing '{action}'", "", *table_markdown(part), ""]
        s = summarise(part)
        points.append({"action": action, "monitor": monitor, "epsilon": eps, **s})
    pts = pd.DataFrame(points)
    lines += [f"![prevented vs false healing]({tradeoff_plot(pts, report_dir / 'closed_loop.png')})", ""]
    lines += goal_lines(pts)
    return lines


def goal_lines(points: pd.DataFrame) -> list[str]:
    """Whether the best monitor at epsilon 0.05 with 'slow' reaches the goal, with what it reached."""
    cand = points[(points["action"] == "slow") & (points["epsilon"].round(6) == 0.05)]
    if cand.empty:
        return ["Goal (epsilon 0.05, 'slow'): not measured in this study."]
    best = cand.sort_values("prevented", ascending=False, na_position="last").iloc[0]
    reached = (math.isfinite(best["prevented"]) and best["prevented"] >= GOAL_PREVENTED
               and math.isfinite(best["false_per_10min"]) and best["false_per_10min"] <= GOAL_FALSE_PER_10MIN)
    why = []
    if not math.isfinite(best["prevented"]):
        why.append("the open-loop runs had no misbehaviour to prevent")
    elif best["prevented"] < GOAL_PREVENTED:
        why.append(f"healing prevented {_pct(best['prevented'])} of the misbehaviours, "
                   f"not {GOAL_PREVENTED:.0%}")
    if not math.isfinite(best["false_per_10min"]):
        why.append("no nominal run was driven with healing")
    elif best["false_per_10min"] > GOAL_FALSE_PER_10MIN:
        why.append(f"{best['false_per_10min']:.2f} false healing episodes per 10 minutes, above "
                   f"{GOAL_FALSE_PER_10MIN:g}")
    verdict = "reached" if reached else "not reached: " + "; ".join(why)
    return [f"Goal (best monitor at epsilon 0.05 with 'slow' prevents >= {GOAL_PREVENTED:.0%} of the misbehaviours "
            f"with <= {GOAL_FALSE_PER_10MIN:g} false healing per 10 min): {best['monitor']} prevented "
            f"{_pct(best['prevented'])} ({best['open_misbehaviours']:.0f} -> {best['misbehaviours']:.0f}) with "
            f"{_num(best['false_per_10min'], 2)} false healing per 10 min: {verdict}."]
