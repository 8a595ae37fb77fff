"""Where the estimated safety gain of handing over parts from the driven one, measured per driven point.

The estimate (`selforacle.evaluation.safety_cost`) holds each open-loop run fixed. Until its first alarm episode a
driven run is its open-loop run (same seed, frames and alarms), so the misbehaviours before it are the same in
both, and every misbehaviour the estimate counts as prevented lies after it. From there the driving model slows
for the takeover time, then the fallback drives, and the car is elsewhere than in the open loop. Per driven
'handover' point (kind, epsilon), over its unexpected-condition runs, this splits the open-loop misbehaviours from
each run's first episode into those the estimate prevents and those it leaves (too late, or outside every
episode), beside the misbehaviours the driven run has there (while the driving model slows, handed over, or
driving outside an episode): the report's measured account of an estimate that misses.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from selforacle.alarms import alarms, episode_spans
from selforacle.evaluation.closed_loop_results import DRIVEN_COUNTS
from selforacle.evaluation.safety_cost import REFERENCES, RunTruth, reference_alarms, run_handover
from selforacle.healing import takeover_frames
from selforacle.labels import episodes
from selforacle.restarts import filtered

#: Columns of `estimate_split`.
SPLIT_COLUMNS = ("monitor", "kind", "epsilon", "runs", "open", "before", "driven_before", "after",
                 "estimate_prevents", "estimate_too_late", "estimate_no_episode", "driven_after",
                 "driven_after_slowing", "driven_after_handed_over", "driven_after_driving", "estimated_gain",
                 "driven_gain")


def log_flags(log: pd.DataFrame, column: str) -> np.ndarray:
    """A 0/1 column of a driving log as booleans (all False where the log lacks it; unreadable cells False)."""
    values = log[column] if column in log else pd.Series(0, index=log.index)
    return pd.to_numeric(values, errors="coerce").fillna(0).to_numpy() > 0


def starts(misbehaviour: np.ndarray) -> np.ndarray:
    """The first frame of each misbehaviour (a maximal run of misbehaviour frames)."""
    return np.asarray(episodes(np.asarray(misbehaviour, dtype=bool))[0], dtype=int)


def first_episode(healing: np.ndarray) -> int:
    """The first frame of a driven run's first alarm episode (the run's length when it has none)."""
    frames = np.flatnonzero(healing)
    return int(frames[0]) if len(frames) else len(healing)


def driven_counts(log: pd.DataFrame) -> dict[str, int]:
    """`DRIVEN_COUNTS` of one driven run's log (healing, fallback and misbehaviour per frame): the frame of its
    first episode, its misbehaviours before it, and those after it while slowing, handed over or driving."""
    healing, fallback = log_flags(log, "healing"), log_flags(log, "fallback")
    at = starts(log_flags(log, "misbehaviour"))
    first = first_episode(healing)
    after = at[at >= first]
    return {"first_episode": first, "driven_before": int((at < first).sum()),
            "driven_after_slowing": int((healing[after] & ~fallback[after]).sum()),
            "driven_after_handed_over": int(fallback[after].sum()),
            "driven_after_driving": int((~healing[after]).sum())}


def open_split(alarm: np.ndarray, misbehaviour: np.ndarray, *, healing: int, takeover: int) -> tuple[int, int, int]:
    """The estimate on one open-loop run's alarms: misbehaviours prevented, those inside an episode begun less than
    the takeover time before them (too late), and those outside every episode."""
    flags = np.asarray(misbehaviour[:len(alarm)], dtype=bool)
    prevented = run_handover(alarm, flags, healing_frames=healing, takeover=takeover).prevented
    first, last = episode_spans(alarm, healing)
    at = starts(flags)
    inside = sum(bool(((first <= t) & (last >= t)).any()) for t in at)
    return prevented, inside - prevented, len(at) - inside


def _alarm(kind: str, epsilon: float, truth: RunTruth, losses: Mapping[str, Mapping[int, np.ndarray]], sid: int,
           monitors: Mapping[str, tuple[str, int, Mapping[float, float]]], window: int, reaction: int) -> np.ndarray:
    if kind in REFERENCES:
        return reference_alarms(kind, truth.misbehaviour, truth.intensity, window=window, reaction=reaction)
    _, filter_k, thetas = monitors[kind]
    theta = {round(float(e), 6): float(t) for e, t in thetas.items()}[round(float(epsilon), 6)]
    loss = losses[kind][sid]
    return alarms(filtered(loss, int(filter_k), truth.misbehaviour[:len(loss)]), theta)


def _gain(left: int, open_count: int) -> float:
    """The share of the open-loop misbehaviours that did not happen (NaN without any)."""
    return 1.0 - left / open_count if open_count else float("nan")


def estimate_split(scores: Mapping[str, pd.DataFrame], monitors: Mapping[str, tuple[str, int, Mapping[float, float]]],
                   truth: Mapping[int, RunTruth], driven: pd.DataFrame, setting_ids: Mapping[tuple, int], *,
                   healing_frames: int, window: int, reaction: int, takeover_s: float) -> pd.DataFrame:
    """One row per driven 'handover' point (`SPLIT_COLUMNS`) over its unexpected-condition runs that stored their
    `driven_counts`. `driven` holds the closed-loop runs (`closed_loop_results.results`), `setting_ids` maps
    (model, track, condition, direction) to the open-loop run's setting id; `scores` and `monitors` as for
    `safety_cost.estimate_curve`. Empty where no point was driven with 'handover' (or none stored the counts)."""
    handover = driven[driven["action"].astype(str).str.startswith("handover") & (driven["condition"] != "nominal")]
    handover = handover[handover["first_episode"].notna()] if "first_episode" in handover else handover.iloc[0:0]
    losses = {kind: {int(sid): part.sort_values("frame")["loss"].to_numpy(dtype=np.float64)
                     for sid, part in scores[kind].groupby("setting_id")}
              for kind in set(handover["kind"]) if kind in monitors and kind in scores}
    rows = []
    for (kind, eps), part in handover.groupby(["kind", "epsilon"], sort=False):
        if kind not in REFERENCES and (kind not in losses or round(float(eps), 6) not in
                                       {round(float(e), 6) for e in monitors[kind][2]}):
            continue  # a monitor without scores, or driven at an epsilon the curve has no threshold for
        n = dict.fromkeys(SPLIT_COLUMNS[3:15], 0)
        for r in part.to_dict("records"):
            sid = setting_ids.get((r["model"], r["track"], r["condition"], r["direction"]))
            if sid is None or sid not in truth or (kind in losses and sid not in losses[kind]):
                continue
            t, first = truth[sid], int(r["first_episode"])
            prevented, late, outside = open_split(
                _alarm(str(kind), float(eps), t, losses, sid, monitors, window, reaction), t.misbehaviour,
                healing=healing_frames, takeover=takeover_frames(takeover_s, t.fps))
            at = starts(t.misbehaviour)
            before = int((at < first).sum())
            counts = {"runs": 1, "open": len(at), "before": before, "driven_before": int(r["driven_before"]),
                      "after": len(at) - before, "estimate_prevents": prevented, "estimate_too_late": late,
                      "estimate_no_episode": outside - before,
                      "driven_after": int(r["driven_after_slowing"] + r["driven_after_handed_over"]
                                          + r["driven_after_driving"]),
                      **{c: int(r[c]) for c in DRIVEN_COUNTS[2:]}}
            for key, value in counts.items():
                n[key] += value
        if not n["runs"]:
            continue
        left = n["before"] + n["estimate_too_late"] + n["estimate_no_episode"]
        rows.append({"monitor": str(part["monitor"].iloc[0]), "kind": str(kind), "epsilon": float(eps), **n,
                     "estimated_gain": _gain(left, n["open"]),
                     "driven_gain": _gain(n["driven_before"] + n["driven_after"], n["open"])})
    return pd.DataFrame(rows, columns=list(SPLIT_COLUMNS))

