"""The oracle of a closed-loop run: a study kind's monitor as the driving model of the run sees it, or a reference.

Any study kind closes the loop through one interface: `monitor_for_run(kind_monitor, model)` (a kind with one
monitor per driving model, or one combining other kinds, answers `for_model(model)`) gives an object with
`threshold(epsilon)`, `filter_k_` and `stream()`, which `OnlineOracle` runs frame by frame on the scale and with
the thresholds that the study's open-loop evaluation used. A strided white-box member scores online the frames
its offline scoring scored (`online_stride`), and the causal filter carries them, as offline.

Two references need no monitor (`REFERENCES`), both a fixed per-frame schedule read from the run's open-loop
recording (`ForesightOracle`, the episodes by `selforacle.alarms`):
- `foresight` alarms on the anomalous window before every open-loop misbehaviour (`reference_alarms`): the bound.
  Where its episode would end it rolls the driving model out `reaction + window` frames on the run's simulator
  and holds the alarm while the rollout misbehaves, and after its first episode it rolls out every half horizon
  as well (`LookaheadForesight`), since after a handover the car is elsewhere than in the open-loop run;
- `condition` alarms on every frame whose injected condition is not nominal (intensity > 0): a weather detector
  that knows the weather perfectly. The condition is a function of simulated time, and every frame advances the
  time by 1/fps, so the open-loop run's schedule is exact for the closed-loop run too.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from selforacle.evaluation.safety_cost import REFERENCES, reference_alarms
from selforacle.study.healing_bound import ForesightOracle, LookaheadForesight

__all__ = ["REFERENCES", "monitor_for_run", "reference_oracle"]


def reference_oracle(reference: str, open_log: pd.DataFrame, *, window: int, reaction: int,
                     healing_frames: int) -> ForesightOracle:
    """The `Oracle` of a reference for the closed-loop run of one open-loop recording's log; the foresight
    reference looks ahead `reaction + window` frames where its episode would end and, after its first episode, every
    half horizon (`LookaheadForesight`)."""
    schedule = reference_alarms(reference, open_log["misbehaviour"].to_numpy(),
                                  open_log.get("intensity", pd.Series(np.zeros(len(open_log)))).to_numpy(),
                                  window=window, reaction=reaction)
    if reference == "foresight":
        return LookaheadForesight(schedule, healing_frames, horizon=reaction + window,
                                 stride=max(1, (reaction + window) // 2))
    return ForesightOracle(schedule, healing_frames)


def monitor_for_run(monitor: Any, model: str, track: str | None = None, direction: str = "normal") -> Any:
    """What watches a run driven by `model` on `track` in `direction`: `monitor.for_run(model, track, direction)`,
    which every study kind answers (a plain monitor: itself, `Monitor.for_run`; a kind with one monitor per driving
    model or a combination of kinds: its `for_model(model)`; the forecaster: the member that never saw the track,
    on the run's route); strided white-box members score online the frames their offline scoring scored."""
    online = monitor.for_run(model, track, direction)
    match_offline_stride(online)
    return online


def on_scoring_runtime(monitor: Any, runtime: str) -> Any:
    """`monitor` with it and each member it is made of scoring on the study's `runtime`, as the study's offline
    scoring loads them (`selforacle.monitors.onnx_scoring.with_scoring_runtime`): the closed loop's monitor runs the
    networks whose scores set its threshold. A part already set up is left as it is."""
    from selforacle.monitors.onnx_scoring import with_scoring_runtime

    for part in _parts(monitor):
        if getattr(part, "scoring_runtime_", None) is None:
            with_scoring_runtime(part, runtime)
    return monitor


def match_offline_stride(monitor: Any) -> None:
    """`match_offline_stride()` on `monitor` and on the members it is made of (`online_parts`): a strided white-box
    member scores online every `score_stride`-th frame, as offline (`Monitor.match_offline_stride`)."""
    for part in _parts(monitor):
        part.match_offline_stride()


def _parts(monitor: Any) -> list[Any]:
    """`monitor` and, recursively, its `online_parts()`, each once."""
    found, stack, seen = [], [monitor], set()
    while stack:
        obj = stack.pop()
        if id(obj) in seen or obj is None:
            continue
        seen.add(id(obj))
        found.append(obj)
        stack += list(obj.online_parts())
    return found
