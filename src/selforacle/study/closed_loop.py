"""The closed-loop study step: every grid run driven again with an online oracle and a healing policy in the loop.

For each monitor of `StudyConfig.closed_loop_monitors` (default: the best two by AUC-PRC over the open-loop
unexpected-condition runs, plus the DeepRoad stand-in if the study has one) and each epsilon of
`StudyConfig.closed_loop_epsilons`, every run of the grid (unexpected conditions and nominal) is driven a second
time, same model, track, condition and seed, with `OnlineOracle(monitor, epsilon)` and the policy
`StudyConfig.closed_loop` ('slow' or 'stop'). Runs go through the study's executor in worker processes, each
into OUT/closed-loop/<action>/<kind>-eps<epsilon>/<run>/ (renamed into place when complete, with a run.json);
each finished run is a step `closed-loop/<action>/<kind>/<epsilon>/<run>` in the results store whose info holds
what the report needs, beside the same numbers of the open-loop run. A rerun, or a second invocation on a
finished study folder, drives only what is missing and reuses the monitors and the open-loop runs.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from selforacle.errors import SelfOracleError
from selforacle.evaluation.closed_loop_results import STEP, results
from selforacle.healing import check_action

if TYPE_CHECKING:
    from selforacle.study.orchestrator import Study

#: Store step holding the default monitor choice.
CHOICE = "closed-loop-monitors"
MPH_TO_MS = 0.44704


def step_key(action: str, kind: str, epsilon: float, run: str) -> str:
    return f"{STEP}/{action}/{kind}/{epsilon:g}/{run}"


def run_dir(out: Path, action: str, kind: str, epsilon: float, run: str) -> Path:
    return Path(out) / STEP / action / f"{kind}-eps{epsilon:g}" / run


def distance_m(log: pd.DataFrame, fps: float) -> float:
    """Distance driven in a recording [m]: the speed column (mph) integrated over its frames."""
    speed = pd.to_numeric(log.get("speed", pd.Series(dtype=float)), errors="coerce").fillna(0.0).to_numpy()
    return float(np.clip(speed, 0, None).sum() * MPH_TO_MS / fps)


def _drive_healed(target: str, monitor_file: str, epsilon: float, healing_frames: int, action: str, model: str,
                  track: str, condition: str, direction: str, laps: int, max_seconds: float | None,
                  seed: int, runtime: str = "torch") -> str:
    """Worker: one grid run with the oracle and the healing policy in the loop (skipped when finished); `runtime`
    is where the driving network runs (see `selforacle.sdc.agent.load_agent`)."""
    import torch

    from selforacle.fileio import atomic_write_json
    from selforacle.monitors import load_monitor
    from selforacle.oracle import OnlineOracle
    from selforacle.study import grid

    torch.set_num_threads(1)
    final = Path(target)
    if (final / "run.json").is_file():
        return final.name
    partial = final.with_name(f".{final.name}.partial")
    shutil.rmtree(partial, ignore_errors=True)
    oracle = OnlineOracle(load_monitor(monitor_file), epsilon=epsilon, healing_frames=healing_frames)
    summary = grid.drive(grid.load_agent(model, runtime=runtime), track, condition, direction, laps, partial,
                         max_seconds=max_seconds, seed=seed, oracle=oracle, healing=action)
    shutil.rmtree(final, ignore_errors=True)
    os.replace(partial, final)
    extra = summary.get("extra", {})
    atomic_write_json(final / "run.json", {
        "frames": summary["frames"], "alarm_frames": summary["alarms"], "sim_seconds": summary["sim_seconds"],
        "healing_frames": extra.get("healing_frames", 0), "episodes": extra.get("episodes", 0),
        "wall_seconds": summary["wall_seconds"]})
    return final.name


def default_monitors(study: Study, monitors: dict[str, Any]) -> tuple[str, ...]:
    """The best two monitor kinds by AUC-PRC over the open-loop unexpected-condition runs, plus DeepRoad if present."""
    from selforacle.evaluation.study_results import Evaluation, monitor_info

    ev = Evaluation(study.store, {k: monitor_info(k, m) for k, m in monitors.items()}, study.labelling)
    return pick_monitors({kind: ev.strict_auc_prc(kind) for kind in monitors})


def chosen_monitors(study: Study, monitors: dict[str, Any]) -> tuple[str, ...]:
    """`default_monitors`, chosen once and kept in the store, so a resumed study closes the loop with the same."""
    info = study.store.step_info(CHOICE)
    if info is None:
        info = {"kinds": list(default_monitors(study, monitors))}
        study.store.mark_done(CHOICE, **info)
    return tuple(info["kinds"])


def pick_monitors(aucs: dict[str, float | None], best: int = 2) -> tuple[str, ...]:
    """The `best` kinds by AUC-PRC (None or NaN ranks last; ties keep the given order), then 'deeproad' if given."""
    def key(kind: str) -> float:
        auc = aucs[kind]
        return -auc if auc is not None and math.isfinite(auc) else math.inf

    ranked = sorted((k for k in aucs if k != "deeproad"), key=key)
    return tuple(ranked[:best] + (["deeproad"] if "deeproad" in aucs else []))


def write_trend_files(folder: Path, monitors: dict[str, Any]) -> list[str]:
    """Save each single-file trend variant (`<kind>-trend` of a one-file monitor) as folder/<kind>-trend.pt, so the
    loop can run it online (its stream is the streaming `Trend`); returns the kinds written. Existing files stay."""
    from selforacle.study.kinds import closes_the_loop, trend_base

    written = []
    for kind, monitor in monitors.items():
        path = Path(folder) / f"{kind}.pt"
        if trend_base(kind) is not None and closes_the_loop(kind) and not path.is_file():
            monitor.save(path)
            written.append(kind)
    return written


def run_closed_loop(study: Study, monitors: dict[str, Any]) -> pd.DataFrame:
    """Drive what is missing of the closed-loop runs, store each finished one; returns `results(study)`."""
    from selforacle.data.recordings import frame_rate, read_log
    from selforacle.monitors.registry import display_name_of
    from selforacle.study.grid import count_episodes
    from selforacle.study.kinds import closes_the_loop

    cfg = study.cfg
    action = check_action(cfg.closed_loop)
    # the loop runs a monitor file online: white-box kinds (one file per driving model) and combo cannot close it yet
    loopable = {k: m for k, m in monitors.items() if closes_the_loop(k)}
    kinds = tuple(cfg.closed_loop_monitors or chosen_monitors(study, loopable))
    missing = [k for k in kinds if k not in loopable]
    if missing:
        raise SelfOracleError(f"--healing-monitors {','.join(missing)}: not a single-file monitor of this study "
                              f"(the closed loop takes {','.join(loopable)})")
    write_trend_files(study.out / "monitors", {k: monitors[k] for k in kinds})
    study.log(f"closed loop ({action}): monitors {', '.join(kinds)} at epsilon "
              f"{', '.join(f'{e:g}' for e in cfg.closed_loop_epsilons)}")
    runs = [r for r in study.grid_runs() if cfg.closed_loop_models is None or r.model in cfg.closed_loop_models]
    todo = [(kind, eps, run) for kind in kinds for eps in cfg.closed_loop_epsilons for run in runs
            if not study.store.is_done(step_key(action, kind, eps, run.name))]
    jobs = [(str(run_dir(study.out, action, kind, eps, run.name)), str(study.monitor_file(kind)),
             float(eps), int(cfg.healing), action, run.model, run.track, run.condition, run.direction, cfg.laps,
             cfg.max_seconds, cfg.seed, cfg.runtime) for kind, eps, run in todo]
    study._pool(jobs, _drive_healed, f"closed loop ({action})")
    open_root = study.out / "grid" / "recordings"
    for kind, eps, run in todo:
        target = run_dir(study.out, action, kind, eps, run.name)
        info = _read_json(target / "run.json")
        log, open_log = read_log(target), read_log(open_root / run.name)
        fps = frame_rate(log)
        open_info = _read_json(open_root / run.name / "run.json")
        obes, crashes = count_episodes(log)
        study.store.mark_done(step_key(action, kind, eps, run.name), **{
            **info, "action": action, "kind": kind, "monitor": display_name_of(monitors[kind]), "epsilon": eps,
            "model": run.model, "track": run.track, "condition": run.condition, "direction": run.direction,
            "obes": obes, "crashes": crashes, "distance_m": distance_m(log, fps),
            "open_misbehaviours": int(open_info["obes"]) + int(open_info["crashes"]),
            "open_frames": len(open_log), "open_distance_m": distance_m(open_log, frame_rate(open_log)),
            "fps": fps,
        })
    return results(study.store)


def _read_json(path: Path) -> dict[str, Any]:
    return json.loads(Path(path).read_text())


#: Columns of `results`.
