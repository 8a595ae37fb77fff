"""The safety-cost curve of handing over to a fallback driver, estimated from a study's open-loop scores.

For a monitor at an epsilon, each open-loop run's filtered scores (causal mean over the monitor's filter k) give
alarms (`selforacle.alarms.alarms`) and alarm episodes (`selforacle.alarms.episode_spans`, the one episode rule,
with the labelling's healing period). Under healing 'handover' the fallback drives an episode [s, e] from frame
s + T to e, T the takeover delay in frames. Then, over the study's runs:

- a misbehaviour (a maximal run of misbehaviour frames starting at t, in an unexpected-condition run) counts as
  *prevented* when an episode began at least T frames before it and lasted until it: s <= t - T and e >= t;
- the *handover share* is the share of the unexpected-condition frames the fallback drives;
- *false handovers* are the episodes of the nominal runs, per 10 minutes of nominal driving;
- the *lead time* of a prevented misbehaviour is (t - s) / fps; the curve gives the median.

The estimate assumes the run goes on as in the open loop; the driven closed loop (`selforacle.study.closed_loop`
with 'handover') measures the same four numbers for the points that validate it. Two references have fixed
alarm schedules (`reference_alarms`): the foresight oracle (the anomalous window before every misbehaviour, the
bound) and the condition oracle (every frame whose injected condition is not nominal). A third, estimated only,
grades the condition oracle: the intensity oracle hands over while the injected intensity exceeds a level
(`INTENSITY_LEVELS`), a weather gauge that knows how bad the weather is. Its curve gives the condition oracle's
handover share at the prevented shares the monitors reach, so "as many failures prevented with less driving handed
over" has a like-for-like comparison below 100% (`beats_intensity`).

The closed-loop target (`HANDOVER_TARGET`): at least 90% prevented, at most 25% of the unexpected-condition driving
handed over, at most one false handover per 10 minutes of nominal driving; `best_driven_point` picks the driven
monitor point nearest to it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from selforacle.alarms import alarms, episode_spans
from selforacle.errors import DataError
from selforacle.labels import episodes
from selforacle.restarts import filtered

#: Epsilons of the curve.
CURVE_EPSILONS = (0.2, 0.1, 0.05, 0.01, 0.001)
#: The reference oracles: alarms on the anomalous windows / whenever the condition is not nominal.
REFERENCES = ("foresight", "condition")
#: The graded reference (estimated only): hands over while the injected intensity exceeds a level.
INTENSITY = "intensity"
#: Its levels (intensity runs from 0 to 1 over a phase; level 0 is the condition oracle itself).
INTENSITY_LEVELS = (0.2, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
#: Columns of the curve table ('level': the intensity oracle's level, NaN on every other row).
CURVE_COLUMNS = ("monitor", "kind", "epsilon", "level", "misbehaviours", "prevented_count", "prevented",
                 "handover_share", "false_per_10min", "median_lead_s", "nominal_minutes")


def foresight_alarms(misbehaviour: np.ndarray, window: int, reaction: int, *, through: bool = False) -> np.ndarray:
    """Per-frame alarm flags of a perfect monitor: True on [t - reaction - window, t - reaction - 1] (clipped at 0)
    for the start t of each episode of consecutive misbehaviour frames; `through`: on [t - reaction - window, t - 1],
    so that healing lasts until the misbehaviour would have started and `healing_frames` frames beyond."""
    m = np.asarray(misbehaviour, dtype=bool)
    alarm = np.zeros(len(m), dtype=bool)
    for t in episodes(m)[0]:
        alarm[max(0, t - reaction - window):t if through else max(0, t - reaction)] = True
    return alarm


def reference_alarms(reference: str, misbehaviour: np.ndarray, intensity: np.ndarray, *, window: int,
                     reaction: int) -> np.ndarray:
    """Per-frame alarm flags of a reference oracle, from one open-loop run's misbehaviour and intensity columns:
    'foresight' `foresight_alarms`, 'condition' intensity > 0 (missing intensity: nominal)."""
    if reference == "foresight":
        return foresight_alarms(np.asarray(misbehaviour, dtype=bool), window, reaction)
    if reference == "condition":
        return intensity_alarms(intensity, 0.0)
    raise DataError(f"unknown reference oracle {reference!r} (known: {', '.join(REFERENCES)})")


def intensity_alarms(intensity: np.ndarray, level: float) -> np.ndarray:
    """Per-frame alarm flags of the intensity oracle: the injected intensity exceeds `level` (missing: nominal)."""
    values = pd.to_numeric(pd.Series(np.asarray(intensity)), errors="coerce").fillna(0.0).to_numpy()
    return values > level


@dataclass(frozen=True)
class RunHandover:
    """What handing over on one run's alarms does, estimated: misbehaviours, those prevented, their lead times
    [frames], frames the fallback drives, episodes."""

    misbehaviours: int
    prevented: int
    leads: tuple[int, ...]
    fallback_frames: int
    episodes: int


def run_handover(alarm: np.ndarray, misbehaviour: np.ndarray, *, healing_frames: int, takeover: int) -> RunHandover:
    """`RunHandover` of one run from its per-frame alarm flags and misbehaviour flags (the rule in the module doc)."""
    first, last = episode_spans(alarm, healing_frames)
    starts = episodes(np.asarray(misbehaviour, dtype=bool))[0]
    leads = []
    for t in starts:
        inside = np.flatnonzero((first <= t) & (last >= t))  # episodes are disjoint: at most one
        if len(inside) and t - first[inside[0]] >= takeover:
            leads.append(int(t - first[inside[0]]))
    fallback = int(np.clip(last - (first + takeover) + 1, 0, None).sum())
    return RunHandover(len(starts), len(leads), tuple(leads), fallback, len(first))


@dataclass(frozen=True)
class RunTruth:
    """One open-loop run of a study: its condition, frame rate, misbehaviour and intensity per frame."""

    condition: str
    fps: float
    misbehaviour: np.ndarray
    intensity: np.ndarray


def study_truth(store: object) -> dict[int, RunTruth]:
    """Every stored run's `RunTruth`, by setting id (a `selforacle.evaluation.store.ResultsStore`)."""
    settings = store.settings()  # type: ignore[attr-defined]
    truth = {}
    for sid, condition, info in zip(settings["id"], settings["condition"], settings["info"], strict=True):
        frames = store.frames(int(sid))  # type: ignore[attr-defined]
        truth[int(sid)] = RunTruth(str(condition), float(info.get("fps", 12.0)),
                                   frames["misbehaviour"].to_numpy().astype(bool),
                                   pd.to_numeric(frames["intensity"], errors="coerce").fillna(0.0).to_numpy())
    return truth


def curve_point(per_run: Sequence[tuple[RunTruth, RunHandover, int]]) -> dict[str, float]:
    """The four numbers over some runs' (truth, estimate, frames): prevented share, handover share, false handovers
    per 10 min of nominal driving, median lead time [s]."""
    unexpected = [(t, h, n) for t, h, n in per_run if t.condition != "nominal"]
    nominal = [(t, h, n) for t, h, n in per_run if t.condition == "nominal"]
    mis = sum(h.misbehaviours for _, h, _ in unexpected)
    prevented = sum(h.prevented for _, h, _ in unexpected)
    frames = sum(n for _, _, n in unexpected)
    minutes = sum(n / t.fps / 60.0 for t, _, n in nominal)
    leads = [lead / t.fps for t, h, _ in unexpected for lead in h.leads]
    return {"misbehaviours": mis, "prevented_count": prevented, "prevented": prevented / mis if mis else math.nan,
            "handover_share": sum(h.fallback_frames for _, h, _ in unexpected) / frames if frames else math.nan,
            "false_per_10min": 10.0 * sum(h.episodes for _, h, _ in nominal) / minutes if minutes else math.nan,
            "median_lead_s": float(np.median(leads)) if leads else math.nan, "nominal_minutes": minutes}


def estimate_curve(scores: Mapping[str, pd.DataFrame], monitors: Mapping[str, tuple[str, int, Mapping[float, float]]],
                   truth: Mapping[int, RunTruth], *, healing_frames: int, window: int, reaction: int,
                   takeover_s: float, references: Sequence[str] = REFERENCES,
                   intensity_levels: Sequence[float] = INTENSITY_LEVELS) -> pd.DataFrame:
    """The estimated curve: one row per monitor and epsilon (`CURVE_COLUMNS`), one per reference, then one per
    level of the intensity oracle (none when `intensity_levels` is empty).

    `scores` maps a kind to its stored scores table (run, frame, loss, setting_id; `ResultsStore.scores`),
    `monitors` a kind to (name, filter k, {epsilon: theta}), `truth` a setting id to its `RunTruth`.
    """
    from selforacle.healing import takeover_frames

    rows = []

    def handover(alarm: np.ndarray, t: RunTruth) -> RunHandover:
        return run_handover(alarm, t.misbehaviour[:len(alarm)], healing_frames=healing_frames,
                            takeover=takeover_frames(takeover_s, t.fps))

    for kind, (name, filter_k, thetas) in monitors.items():
        df = scores[kind]
        runs = [(int(sid), filtered(part["loss"].to_numpy(), int(filter_k),  # restarts from the run's own truth
                                    truth[int(sid)].misbehaviour[:len(part)]))
                for sid, part in df.sort_values(["setting_id", "frame"]).groupby("setting_id", sort=False)
                if int(sid) in truth]
        for eps, theta in thetas.items():
            per_run = [(truth[sid], handover(alarms(s, theta), truth[sid]), len(s)) for sid, s in runs]
            rows.append({"monitor": name, "kind": kind, "epsilon": float(eps), "level": math.nan,
                         **curve_point(per_run)})
    for ref in references:
        per_run = [(t, handover(reference_alarms(ref, t.misbehaviour, t.intensity, window=window, reaction=reaction),
                                t), len(t.misbehaviour)) for t in truth.values()]
        rows.append({"monitor": f"{ref.upper()} ORACLE", "kind": ref, "epsilon": math.nan, "level": math.nan,
                     **curve_point(per_run)})
    for level in intensity_levels:
        per_run = [(t, handover(intensity_alarms(t.intensity, float(level)), t), len(t.misbehaviour))
                   for t in truth.values()]
        rows.append({"monitor": f"{INTENSITY.upper()} ORACLE", "kind": INTENSITY, "epsilon": math.nan,
                     "level": float(level), **curve_point(per_run)})
    return pd.DataFrame(rows, columns=list(CURVE_COLUMNS))


def monitor_rows(curve: pd.DataFrame) -> pd.DataFrame:
    """The rows of real monitors (no reference, no intensity level)."""
    return curve[~curve["kind"].isin((*REFERENCES, INTENSITY))]


def beats_condition(curve: pd.DataFrame) -> list[dict[str, float | str]]:
    """Monitors with a point that prevents at least the condition oracle's share with less time handed over: per
    monitor its best such point (least handover share) and the percentage points of handover share it saves."""
    cond = curve[curve["kind"] == "condition"]
    if cond.empty or not math.isfinite(float(cond["prevented"].iloc[0])):
        return []
    prevented, share = float(cond["prevented"].iloc[0]), float(cond["handover_share"].iloc[0])
    found = []
    for monitor, part in monitor_rows(curve).groupby("monitor", sort=False):
        better = part[(part["prevented"] >= prevented) & (part["handover_share"] < share)]
        if len(better):
            best = better.sort_values("handover_share").iloc[0]
            found.append({"monitor": str(monitor), "epsilon": float(best["epsilon"]),
                          "prevented": float(best["prevented"]), "handover_share": float(best["handover_share"]),
                          "saved_pp": 100.0 * (share - float(best["handover_share"]))})
    return sorted(found, key=lambda r: -float(r["saved_pp"]))


def estimate_on_driven_runs(scores: Mapping[str, pd.DataFrame],
                            monitors: Mapping[str, tuple[str, int, Mapping[float, float]]],
                            truth: Mapping[int, RunTruth], run_models: Mapping[int, str], driven: pd.DataFrame,
                            **kwargs: Any) -> pd.DataFrame:
    """The estimate of each driven 'handover' point over the driving models whose runs it drove, where those are
    not every model: the like-for-like figure beside the driven one. `driven` holds the closed-loop runs (kind,
    epsilon, model, action), `run_models` a setting id's driving model; rows as `estimate_curve`'s, plus
    'models'."""
    every = set(run_models.values())
    handover = driven[driven["action"].astype(str).str.startswith("handover")]
    rows = []
    for (kind, eps), part in handover.groupby(["kind", "epsilon"], sort=False):
        models = set(part["model"].astype(str))
        if models >= every:
            continue
        subset = {sid: t for sid, t in truth.items() if run_models.get(sid) in models}
        if kind in REFERENCES:
            est = estimate_curve(scores, {}, subset, references=(str(kind),), intensity_levels=(), **kwargs)
        elif kind in monitors:
            name, k, thetas = monitors[kind]
            picked = {e: th for e, th in thetas.items() if round(float(e), 6) == round(float(eps), 6)}
            est = estimate_curve(scores, {kind: (name, k, picked)}, subset, references=(), intensity_levels=(),
                                 **kwargs)
        else:
            continue
        rows += [{**r, "models": ",".join(sorted(models))} for r in est.to_dict("records")]
    return pd.DataFrame(rows, columns=[*CURVE_COLUMNS, "models"])


def beats_intensity(curve: pd.DataFrame) -> list[dict[str, float | str]]:
    """Monitors with a point that hands over less than the condition and intensity oracle at the same prevented
    share: the oracle's handover share there is interpolated linearly between its points (at each prevented share
    its least handover share), and only monitor points within the oracle's range of prevented shares are compared.
    Per monitor its point of largest saving."""
    oracle = curve[curve["kind"].isin(("condition", INTENSITY))].astype({"prevented": float, "handover_share": float})
    oracle = oracle[np.isfinite(oracle["prevented"]) & np.isfinite(oracle["handover_share"])]
    if oracle.empty:
        return []
    line = oracle.groupby("prevented")["handover_share"].min().sort_index()
    low, high = float(line.index.min()), float(line.index.max())
    found = []
    for monitor, part in monitor_rows(curve).groupby("monitor", sort=False):
        best: dict[str, float | str] | None = None
        for r in part.to_dict("records"):
            p, h = float(r["prevented"]), float(r["handover_share"])
            if not (math.isfinite(p) and low <= p <= high):
                continue
            rival = float(np.interp(p, line.index.to_numpy(), line.to_numpy()))
            saved = 100.0 * (rival - h)
            if saved > 0 and (best is None or saved > float(best["saved_pp"])):
                best = {"monitor": str(monitor), "epsilon": float(r["epsilon"]), "prevented": p,
                        "handover_share": h, "oracle_handover_share": rival, "saved_pp": saved}
        if best is not None:
            found.append(best)
    return sorted(found, key=lambda r: -float(r["saved_pp"]))


@dataclass(frozen=True)
class HandoverTarget:
    """The closed-loop target of a handover point: at least `prevented` of the misbehaviours prevented, at most
    `handover_share` of the unexpected-condition driving handed over, at most `false_per_10min` false handovers."""

    prevented: float = 0.9
    handover_share: float = 0.25
    false_per_10min: float = 1.0


#: The one definition of the closed-loop target (a point's columns as `curve_point` and the driven tables name them).
HANDOVER_TARGET = HandoverTarget()
#: The report's names of the reference oracles, never a candidate for the best driven point.
REFERENCE_NAMES = tuple(f"{ref.upper()} ORACLE" for ref in (*REFERENCES, INTENSITY))


def _figure(point: Mapping[str, Any], key: str) -> float:
    value = point.get(key)
    try:
        return float(value) if value is not None else math.nan
    except (TypeError, ValueError):
        return math.nan


def shortfalls(point: Mapping[str, Any], target: HandoverTarget = HANDOVER_TARGET) -> dict[str, float]:
    """Each criterion's relative miss of the target (0 where met, NaN where the point lacks the figure): the gap
    to the bound as a share of the bound, so that the three add up on one scale."""
    gaps = {"prevented": (target.prevented - _figure(point, "prevented"), target.prevented),
            "handover_share": (_figure(point, "handover_share") - target.handover_share, target.handover_share),
            "false_per_10min": (_figure(point, "false_per_10min") - target.false_per_10min, target.false_per_10min)}
    return {k: gap if math.isnan(gap) else max(0.0, gap) / max(bound, 1e-9) for k, (gap, bound) in gaps.items()}


def criteria_met(point: Mapping[str, Any], target: HandoverTarget = HANDOVER_TARGET) -> dict[str, bool]:
    """Per criterion of the target, whether the point meets it (a missing figure meets nothing)."""
    return {k: v == 0.0 for k, v in shortfalls(point, target).items()}


def best_driven_point(driven: pd.DataFrame, target: HandoverTarget = HANDOVER_TARGET) -> dict[str, Any] | None:
    """The driven monitor point (references excluded) that meets the most criteria of the target, ties broken by
    the fewest missing figures, then the smallest total relative shortfall; None without a monitor point. The row
    comes with 'met' (how many criteria), 'meets' (per criterion) and 'shortfall' (the finite misses summed)."""
    if driven.empty:
        return None
    refs = driven["monitor"].astype(str).isin(REFERENCE_NAMES)
    if "kind" in driven:
        refs |= driven["kind"].astype(str).isin((*REFERENCES, INTENSITY))
    best: tuple[tuple[int, int, float], dict[str, Any]] | None = None
    for r in driven[~refs].to_dict("records"):
        miss = shortfalls(r, target)
        finite = [v for v in miss.values() if math.isfinite(v)]
        met = sum(v == 0.0 for v in finite)
        key = (-met, len(miss) - len(finite), sum(finite))
        if best is None or key < best[0]:
            best = (key, {**r, "met": met, "meets": criteria_met(r, target), "shortfall": sum(finite)})
    return None if best is None else best[1]
