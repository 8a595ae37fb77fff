"""The safety-cost section's account of the estimate against the driven loop: where they part, and why, measured
(`selforacle.evaluation.estimate_split`)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from selforacle.report.tables import num, pct

#: The estimate holds for a driven point when its safety gain is within this many points of the driven one ...
GAIN_POINTS = 0.05
#: ... and its false handovers per 10 minutes within this factor of the driven ones (both zero: within).
FALSE_FACTOR = 1.5


def false_within(estimated: float, driven: float, factor: float = FALSE_FACTOR) -> bool:
    """Whether two false-handover rates agree within `factor` (both zero agree; one zero and not the other do
    not; an undefined one agrees with nothing)."""
    if not (math.isfinite(estimated) and math.isfinite(driven)):
        return False
    if estimated == 0 or driven == 0:
        return estimated == driven
    return max(estimated, driven) / min(estimated, driven) <= factor


def _float(row: dict[str, Any], key: str) -> float:
    value = row.get(key)
    return float(value) if value is not None else math.nan


def split_lines(split: list[dict], estimated: Callable[[str, float], dict], driven: Callable[[str, float], dict]) \
        -> list[str]:
    """The table of each driven point's split and a sentence on every point where the estimate does not hold
    (empty without a split). `estimated` and `driven` give a point's estimated (over its driven runs) and driven
    figures by (monitor, epsilon)."""
    if not split:
        return []
    lines = ["", "### Where the estimate parts from the driven loop, measured", "",
             "Over each driven point's unexpected-condition runs (`report/estimate_split.csv`). Until its first alarm "
             "episode a driven run is its open-loop run, so the misbehaviours *before* it are the same in both; "
             "after it the estimate holds the open-loop run fixed and *prevents* some of its misbehaviours, leaving "
             "others *too late* (inside an episode begun less than the takeover time before them) or *outside* "
             "every episode, while the driven car is elsewhere and has its own misbehaviours: while the driving "
             "model *slows* for the takeover, *handed over*, or *driving* outside an episode. The estimate holds "
             f"where its safety gain is within {GAIN_POINTS * 100:.0f} points of the driven one and its false "
             f"handovers within a factor of {FALSE_FACTOR:g} of the driven ones.", "",
             "| monitor | epsilon | runs | misbehaviours open loop | before the first episode (driven) "
             "| after it, estimate: prevents / too late / outside | after it, driven: slowing / handed over / "
             "driving | safety gain est. / driven | false per 10 min est. / driven | estimate holds |",
             "|" + "---|" * 10]
    misses = []
    for r in split:
        eps = float(r["epsilon"])
        est_false = _float(estimated(r["monitor"], eps), "false_per_10min")
        drv_false = _float(driven(r["monitor"], eps), "false_per_10min")
        gains = (_float(r, "estimated_gain"), _float(r, "driven_gain"))
        holds = abs(gains[0] - gains[1]) <= GAIN_POINTS + 1e-9 and false_within(est_false, drv_false)  # NaN: no
        eps_text = f"{eps:g}" if math.isfinite(eps) else "reference"
        lines.append(f"| {r['monitor']} | {eps_text} | {r['runs']} | {r['open']} | {r['before']} "
                     f"({r['driven_before']}) | {r['estimate_prevents']} / {r['estimate_too_late']} / "
                     f"{r['estimate_no_episode']} | {r['driven_after_slowing']} / {r['driven_after_handed_over']} / "
                     f"{r['driven_after_driving']} | {pct(gains[0])} / {pct(gains[1])} | {num(est_false, 2)} / "
                     f"{num(drv_false, 2)} | {'yes' if holds else 'no'} |")
        if not holds:
            misses.append(f"{r['monitor']} at {eps_text}: of the {r['after']} open-loop misbehaviours after the "
                          f"first episode the estimate leaves {r['estimate_too_late']} too late and "
                          f"{r['estimate_no_episode']} outside every episode, and the driven runs had "
                          f"{r['driven_after']} there ({r['driven_after_driving']} while driving outside an "
                          f"episode), so the estimate says {pct(gains[0])} and the loop {pct(gains[1])}; false "
                          f"handovers {num(est_false, 2)} estimated against {num(drv_false, 2)} driven")
    if misses:
        lines += ["", "Where the estimate does not hold: " + "; ".join(misses) + ". A handover moves the car off "
                  "its open-loop run, so a misbehaviour the estimate leaves may not happen and another may; the "
                  "estimate cannot count either."]
    return lines
