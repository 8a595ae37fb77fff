"""The closed-loop section of the study report, rendered from the stored tables: misbehaviours prevented by
healing, its cost, false healing.

Per healing action, monitor and epsilon, one table over driving model, track and condition with totals:
misbehaviour episodes of the open-loop run and of the run with healing, the share prevented, the frames under
healing as a share of the run, the distance per minute against the open-loop run and, on nominal runs, the
healing episodes per 10 minutes of driving (false healing). A plot puts the share prevented against false
healing for each monitor at each epsilon.

The safety-cost section names its quantities as Guerin et al. (2023) do (safety gain, residual hazard,
availability cost) beside the shares they are, and ends with the driven point nearest to the closed-loop target.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pandas as pd

from selforacle.healing import TAKEOVER_S
from selforacle.report.estimate_split import split_lines
from selforacle.report.plots import SAFETY_COST_MONITORS, safety_cost_plot, tradeoff_plot
from selforacle.report.tables import num, pct

HEAD = ("| model | track | condition | misbehaviours open loop | with healing | prevented | frames under healing "
        "| m/min open loop | m/min with healing | false healing per 10 min |")


def _line(label: tuple[str, str, str], s: dict[str, float], nominal: bool) -> str:
    cells = list(label)
    cells += ["", "", ""] if nominal else [f"{s['open_misbehaviours']:.0f}", f"{s['misbehaviours']:.0f}",
                                           pct(s["prevented"])]
    cells += [pct(s["healing_share"]), num(s["open_distance_per_min"], 0), num(s["distance_per_min"], 0),
              num(s["false_per_10min"], 2) if s["nominal_minutes"] > 0 else ""]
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
    lines += [f"**Best closed loop.** {headline(tables)}"]
    lines += ["", "Time of the closed loop per healing setting, monitor and epsilon (wall clock of its runs, summed "
              "over the workers):", "", "| healing | monitor | epsilon | runs | time [min] | per run [s] |",
              "|---|---|---|---|---|---|"]
    for t in tables:
        runs, wall = t["total"].get("runs", math.nan), t["total"].get("wall_seconds", math.nan)
        per_run = wall / runs if runs and math.isfinite(wall) else math.nan
        lines.append(f"| {t['action']} | {t['monitor']} | {t['epsilon']:g} | {num(runs, 0)} | {num(wall / 60)} | "
                     f"{num(per_run)} |")
    return lines


def headline(tables: list[dict]) -> str | None:
    """The closed loop in one sentence: the monitor, epsilon and action that prevented the largest share of the
    misbehaviours, with its false healing on nominal runs (None without closed-loop runs)."""
    totals = [(t, t["total"]) for t in tables]
    scored = [(t, s) for t, s in totals if s.get("prevented") is not None and math.isfinite(s["prevented"])]
    if not scored:
        if not totals:
            return None
        table = totals[0][0]
        return (f"{table['monitor']} at epsilon {table['epsilon']:g} with healing '{table['action']}' was driven, "
                "but the open-loop runs had no misbehaviour to prevent.")

    def rank(item: tuple[dict, dict]) -> tuple[float, float]:
        false = item[1].get("false_per_10min")
        return (item[1]["prevented"], -(false if false is not None and math.isfinite(false) else math.inf))

    table, total = max(scored, key=rank)
    false = total.get("false_per_10min")
    return (f"{table['monitor']} at epsilon {table['epsilon']:g} with healing '{table['action']}' prevented "
            f"{pct(total['prevented'])} of the misbehaviours ({total['open_misbehaviours']:.0f} open loop -> "
            f"{total['misbehaviours']:.0f}), with "
            + (f"{num(false, 2)} false healing episodes per 10 min of nominal driving."
               if false is not None and math.isfinite(false) else "no nominal run driven with healing."))


def point_row(table: pd.DataFrame, monitor: str, eps: float) -> dict:
    """A monitor's row of an estimated or driven table at epsilon `eps` (to 6 places), else its row without an
    epsilon (a reference's); any of its rows for a non-finite `eps`; {} without one."""
    part = table[table["monitor"] == monitor]
    if math.isfinite(eps):
        exact = part[part["epsilon"].astype(float).round(6) == round(eps, 6)]
        part = exact if len(exact) else part[part["epsilon"].astype(float).isna()]
    return part.iloc[0].to_dict() if len(part) else {}


def driven_handover(tables: list[dict]) -> pd.DataFrame:
    """The driven closed-loop totals of the 'handover' settings: monitor, epsilon and the curve's four numbers."""
    rows = [{"action": t["action"], "monitor": t["monitor"], "epsilon": t["epsilon"],
             **{k: t["total"].get(k, math.nan) for k in ("prevented", "handover_share", "false_per_10min",
                                                         "median_lead_s", "open_misbehaviours", "misbehaviours")}}
            for t in tables if str(t["action"]).startswith("handover")]
    return pd.DataFrame(rows, columns=["action", "monitor", "epsilon", "prevented", "handover_share",
                                       "false_per_10min", "median_lead_s", "open_misbehaviours", "misbehaviours"])


def safety_cost_markdown(curve: list[dict], tables: list[dict], report_dir: Path, takeover_s: float = TAKEOVER_S,
                         same_runs: list[dict] | None = None, split: list[dict] | None = None) -> list[str]:
    """The safety-cost section: the estimated curve per monitor and epsilon with the driven figures beside it, the
    estimate over the driven runs where a point was driven on some driving models only (`same_runs`), where and
    why the estimate parts from the driven loop (`split`, `selforacle.evaluation.estimate_split`), the plot, and
    one sentence on the monitors that beat the condition oracle (empty without a curve)."""
    if not curve:
        return []

    est = pd.DataFrame(curve)
    if "level" not in est:
        est["level"] = math.nan  # results stored before the intensity oracle
    est = est.astype({c: float for c in ("epsilon", "level", "prevented", "handover_share", "false_per_10min",
                                         "median_lead_s")})
    driven = driven_handover(tables)
    lines = ["## Safety-cost curve: what each alarm buys with a handover", "",
             f"Healing 'handover': the fallback drives from {takeover_s:g} s after an alarm episode starts to its "
             "end. *Estimated* from the open-loop scores: a misbehaviour counts as prevented when an episode began "
             f"at least {takeover_s:g} s before it and lasted until it. *Driven*: the closed loop with 'handover'. "
             "Named as in Guerin et al. (2023), who evaluate runtime monitors by safety gain, residual hazard and "
             "availability cost: *safety gain (prevented)*: share of the unexpected-condition misbehaviours "
             "prevented; *residual hazard*: the share left, 1 - safety gain (the misbehaviours that still happen); "
             "*availability cost (handed over)*: share of the unexpected-condition frames the fallback drove, "
             "together with *false* handovers, episodes per 10 minutes of nominal driving; *lead*: median seconds "
             "from the handover to the misbehaviour it prevented." + driven_scope(tables), "",
             "| monitor | epsilon | safety gain (prevented) est. | driven | residual hazard driven "
             "| availability cost (handed over) est. | driven | false per 10 min est. | driven | lead [s] est. "
             "| driven |", "|" + "---|" * 11]

    def driven_of(monitor: str, eps: float) -> dict:
        return point_row(driven, monitor, eps)

    for r in est.to_dict("records"):
        d = driven_of(r["monitor"], r["epsilon"])
        eps = (f"{r['epsilon']:g}" if math.isfinite(r["epsilon"]) else
               f"intensity > {r['level']:g}" if math.isfinite(r["level"]) else "reference")
        lines.append(f"| {r['monitor']} | {eps} | {pct(r['prevented'])} | {pct(d.get('prevented'))} | "
                     f"{pct(1.0 - d['prevented'] if 'prevented' in d else None)} | {pct(r['handover_share'])} | {pct(d.get('handover_share'))} | "
                     f"{num(r['false_per_10min'], 2)} | {num(d.get('false_per_10min'), 2)} | "
                     f"{num(r['median_lead_s'])} | {num(d.get('median_lead_s'))} |")
    lines += same_runs_lines(same_runs or [], driven_of)
    like_for_like = pd.DataFrame(same_runs or [], columns=list(est.columns))

    def estimated_of(monitor: str, eps: float) -> dict:
        """The estimate over the point's driven runs: its own row where it was driven on some models only."""
        return point_row(like_for_like, monitor, eps) or point_row(est, monitor, eps)

    lines += split_lines(split or [], estimated_of, driven_of)
    figure = safety_cost_plot(est, driven, report_dir / "safety_cost.png")
    lines += ["", f"![prevented vs handed over]({figure})", "",
              "Read: a monitor is worth its alarms where its line lies above and left of the condition oracle's "
              "star (as many failures prevented, less driving handed over). The dashed line is the intensity "
              "oracle, which hands over while the injected intensity exceeds a level: a weather gauge that knows "
              "how bad the weather is (estimated only). At most "
              f"{SAFETY_COST_MONITORS} monitors are drawn (those driven, then the largest margin of the prevented "
              "share over the handed-over share); the table above and safety_cost.csv have every monitor.", "", beats_sentence(est), "", beats_intensity_sentence(est)]
    target = target_sentence(driven)
    return lines + (["", target] if target else [])


def same_runs_lines(same_runs: list[dict], driven_of: Any) -> list[str]:
    """The driven points of some driving models only, beside the estimate over the same runs (like for like)."""
    if not same_runs:
        return []
    lines = ["", "Driven on some driving models only, beside the estimate over the same runs:", "",
             "| monitor | epsilon | driven models | safety gain (prevented) est. | driven | availability cost (handed "
             "over) est. | driven | false per 10 min est. | driven |", "|" + "---|" * 9]
    for r in same_runs:
        eps = float(r["epsilon"]) if r.get("epsilon") is not None else math.nan
        d = driven_of(r["monitor"], eps)
        lines.append(f"| {r['monitor']} | {'reference' if not math.isfinite(eps) else f'{eps:g}'} | "
                     f"{r['models'].replace(',', ', ')} | {pct(r['prevented'])} | {pct(d.get('prevented'))} | "
                     f"{pct(r['handover_share'])} | {pct(d.get('handover_share'))} | "
                     f"{num(r['false_per_10min'], 2)} | {num(d.get('false_per_10min'), 2)} |")
    return lines


def driven_scope(tables: list[dict]) -> str:
    """A sentence naming, per driven 'handover' point that covers some driving models only, those models ('' when
    every driven point covers the same models, or none was driven)."""
    scopes = {(str(t["monitor"]), float(t["epsilon"])): sorted({str(r["model"]) for r in t.get("rows", ())})
              for t in tables if str(t["action"]).startswith("handover")}
    if not scopes:
        return ""
    every = sorted({m for models in scopes.values() for m in models})
    partial = [f"{monitor} ({', '.join(models)})" for (monitor, _), models in scopes.items() if models != every]
    text = f" The estimates cover every run; the driven figures cover the runs of {', '.join(every)}"
    if partial:
        text += f", and of fewer models for {'; '.join(partial)}"
    return text + "."


def target_sentence(driven: pd.DataFrame) -> str | None:
    """One sentence: the driven monitor point nearest to the closed-loop target (`safety_cost.best_driven_point`),
    its three figures and how many criteria it meets (None without a driven monitor point)."""
    from selforacle.evaluation.safety_cost import HANDOVER_TARGET as T
    from selforacle.evaluation.safety_cost import best_driven_point

    best = best_driven_point(driven)
    if best is None:
        return None
    false = "false handover" if T.false_per_10min == 1 else "false handovers"
    meets = "meets the target" if best["met"] == len(best["meets"]) else f"meets {best['met']} of {len(best['meets'])}"
    return (f"Best driven point against the target (>= {T.prevented:.0%} prevented, <= {T.handover_share:.0%} "
            f"handed over, <= {T.false_per_10min:g} {false} per 10 min): {best['monitor']} at epsilon "
            f"{best['epsilon']:g}: {pct(best['prevented'])} prevented, {pct(best['handover_share'])} handed over, "
            f"{num(best['false_per_10min'], 2)} per 10 min; {meets}.")


def beats_sentence(curve: pd.DataFrame) -> str:
    """One sentence: which monitors beat the condition oracle (estimated), and by how much handover share."""
    from selforacle.evaluation.safety_cost import beats_condition

    cond = curve[curve["kind"] == "condition"]
    if cond.empty:
        return "The condition oracle was not estimated."
    winners = beats_condition(curve)
    ref = (f"the condition oracle ({pct(float(cond['prevented'].iloc[0]))} prevented with "
           f"{pct(float(cond['handover_share'].iloc[0]))} handed over)")
    if not winners:
        return f"No monitor beats {ref}: none prevents as many misbehaviours with less driving handed over."
    parts = [f"{w['monitor']} at epsilon {w['epsilon']:g} ({pct(w['prevented'])} with {pct(w['handover_share'])}, "
             f"{w['saved_pp']:.0f} points less)" for w in winners]
    return f"Beating {ref}, estimated: " + "; ".join(parts) + "."


def beats_intensity_sentence(curve: pd.DataFrame) -> str:
    """One sentence: which monitors hand over less than the condition and intensity oracle at the same prevented
    share (estimated, `beats_intensity`), and by how much."""
    from selforacle.evaluation.safety_cost import INTENSITY, beats_intensity

    if not (curve["kind"] == INTENSITY).any():
        return ""
    winners = beats_intensity(curve)
    if not winners:
        return ("At equal prevented share no monitor hands over less than the condition oracle graded by "
                "intensity: within the prevented shares its levels reach, every monitor point hands over at least "
                "as much as the oracle's line.")
    parts = [f"{w['monitor']} at epsilon {w['epsilon']:g} ({pct(w['prevented'])} with {pct(w['handover_share'])} "
             f"against the oracle's {pct(w['oracle_handover_share'])}, {w['saved_pp']:.1f} points less)"
             for w in winners]
    return "Handing over less than the condition oracle graded by intensity at equal prevented share, estimated: " \
           + "; ".join(parts) + "."
