"""The closed-loop study step: every grid run driven again with an online oracle and a healing policy in the loop.

For each monitor of `StudyConfig.closed_loop_monitors` (default: the best two by AUC-PRC over the open-loop
unexpected-condition runs, plus the DeepRoad stand-in if the study has one; any study kind, and the references
`foresight` and `condition` of `selforacle.study.online`) and each epsilon of `StudyConfig.closed_loop_epsilons`,
every run of the grid (unexpected conditions and nominal) is driven a second time, same model, track, condition
and seed, with the oracle of the run's driving model (`online.monitor_for_run`) and the policy
`StudyConfig.closed_loop` ('slow', 'stop' or 'handover' to `StudyConfig.closed_loop_fallback` after
`closed_loop_takeover_s`). Runs go through the study's executor in worker processes, each into
OUT/closed-loop/<action>/<kind>-eps<epsilon>/<run>/ (the driving log only, renamed into place when complete, with a
run.json); each finished run is a step `closed-loop/<action>/<kind>/<epsilon>/<run>` in the results store whose
info holds what the report needs, beside the same numbers of the open-loop run. A rerun, or a second invocation on
a finished study folder, drives only what is missing and reuses the monitors and the open-loop runs.

The step reads the study through `StudyContext` and the workers load its monitors with the loader the caller
passes (the orchestrator's `study_monitors`): it does not import the orchestrator.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from selforacle.data.recordings import LOG_NAME
from selforacle.errors import SelfOracleError
from selforacle.evaluation.closed_loop_results import STEP, results
from selforacle.evaluation.estimate_split import driven_counts, log_flags
from selforacle.healing import TAKEOVER_S, check_action
from selforacle.study.context import StudyContext
from selforacle.study.online import REFERENCES

#: Loads every monitor of a study in a worker, from its config (`orchestrator.study_monitors`).
MonitorLoader = Callable[[Any], dict[str, Any]]

#: Store step holding the default monitor choice.
CHOICE = "closed-loop-monitors"
MPH_TO_MS = 0.44704


def action_label(action: str, fallback: str = "expert", takeover_s: float = TAKEOVER_S) -> str:
    """The closed loop's name of a healing setting: the action, and for 'handover' with another fallback or
    takeover time than 'expert' and `TAKEOVER_S`, those too ('handover-dave2-2.5s')."""
    if action != "handover" or (fallback == "expert" and takeover_s == TAKEOVER_S):
        return action
    name = re.sub(r"[^\w.+-]", "_", str(fallback))
    return f"handover-{name}-{takeover_s:g}s"


def step_key(action: str, kind: str, epsilon: float, run: str) -> str:
    return f"{STEP}/{action}/{kind}/{epsilon:g}/{run}"


def run_dir(out: Path, action: str, kind: str, epsilon: float, run: str) -> Path:
    return Path(out) / STEP / action / f"{kind}-eps{epsilon:g}" / run


def distance_m(log: pd.DataFrame, fps: float) -> float:
    """Distance driven in a recording [m]: the speed column (mph) integrated over its frames."""
    speed = pd.to_numeric(log.get("speed", pd.Series(dtype=float)), errors="coerce").fillna(0.0).to_numpy()
    return float(np.clip(speed, 0, None).sum() * MPH_TO_MS / fps)


#: Monitors a worker has loaded, by study folder and kind: a worker drives many runs.
_STUDY_MONITORS: dict[tuple[str, str], dict[str, Any]] = {}


def _oracle(job: dict[str, Any]) -> Any:
    """The online oracle of one closed-loop job: a reference's schedule, or the study kind's monitor of the run's
    driving model (loaded once per worker with `job['loader']`, with only the kinds it is made of: every kind of a
    full study held in each worker takes several GB more)."""
    from dataclasses import replace

    from selforacle.data.recordings import read_log
    from selforacle.oracle import OnlineOracle
    from selforacle.study.kinds import kinds_for
    from selforacle.study.online import monitor_for_run, on_scoring_runtime, reference_oracle

    if job["kind"] in REFERENCES:
        return reference_oracle(job["kind"], read_log(job["open_dir"]), window=job["window"],
                                reaction=job["reaction"], healing_frames=job["healing_frames"])
    config, kind = job["config"], job["kind"]
    key = (str(config.out), kind)
    if key not in _STUDY_MONITORS:
        _STUDY_MONITORS.clear()
        _STUDY_MONITORS[key] = job["loader"](replace(config, monitors=kinds_for((kind,))))
    monitor = on_scoring_runtime(monitor_for_run(_STUDY_MONITORS[key][kind], job["model"], job["track"],
                                                 job.get("direction", "normal")), job["runtime"])
    return OnlineOracle(monitor, epsilon=job["epsilon"], healing_frames=job["healing_frames"])


def _drive_healed(job: dict[str, Any]) -> str:
    """Worker: one grid run with the oracle and the healing policy in the loop, the driving log only (skipped when
    finished); the driving network runs on `job['runtime']` (see `selforacle.sdc.agent.load_agent`)."""
    import torch

    from selforacle.fileio import atomic_write_json
    from selforacle.study import grid

    torch.set_num_threads(1)
    final = Path(job["target"])
    if (final / "run.json").is_file():
        return final.name
    started = time.perf_counter()
    partial = final.with_name(f".{final.name}.partial")
    shutil.rmtree(partial, ignore_errors=True)
    oracle = _oracle(job)
    handover = job["action"] == "handover"
    # until the policy first acts the run is its open-loop run: its frames come from that recording
    open_dir = Path(job["open_dir"])
    summary = grid.drive(grid.worker_agent(job["model"], job["runtime"]), job["track"], job["condition"],
                         job["direction"], job["laps"], partial, max_seconds=job["max_seconds"], seed=job["seed"],
                         oracle=oracle, healing=job["action"], images=False,
                         replay_from=open_dir if (open_dir / LOG_NAME).is_file() else None,
                         **({"fallback": job["fallback"], "takeover_s": job["takeover_s"]} if handover else {}))
    shutil.rmtree(final, ignore_errors=True)
    os.replace(partial, final)
    extra = summary.get("extra", {})
    atomic_write_json(final / "run.json", {
        "frames": summary["frames"], "alarm_frames": summary["alarms"], "sim_seconds": summary["sim_seconds"],
        "healing_frames": extra.get("healing_frames", 0), "episodes": extra.get("episodes", 0),
        "fallback_frames": extra.get("fallback_frames", 0), "wall_seconds": time.perf_counter() - started,
        "replayed_frames": extra.get("replayed_frames", 0),
        **({"fallback": job["fallback"], "takeover_s": job["takeover_s"]} if handover else {})})
    return final.name


def default_monitors(study: StudyContext, monitors: dict[str, Any]) -> tuple[str, ...]:
    """The best two monitor kinds by AUC-PRC over the open-loop unexpected-condition runs, plus DeepRoad if present."""
    from selforacle.evaluation.study_results import Evaluation, monitor_info

    ev = Evaluation(study.store, {k: monitor_info(k, m) for k, m in monitors.items()}, study.labelling)
    return pick_monitors({kind: ev.strict_auc_prc(kind) for kind in monitors})


def chosen_monitors(study: StudyContext, monitors: dict[str, Any]) -> tuple[str, ...]:
    """`default_monitors`, chosen once and kept in the store, so a resumed study closes the loop with the same."""
    info = study.store.step_info(CHOICE)
    if info is None:
        info = {"kinds": list(default_monitors(study, monitors))}
        study.store.mark_done(CHOICE, **info)
    return tuple(info["kinds"])


def pick_monitors(aucs: dict[str, float | None], best: int = 2) -> tuple[str, ...]:
    """The `best` ranked kinds by AUC-PRC (None or NaN ranks last; ties keep the given order), then every stand-in
    given (a kind that declares itself unranked, `Monitor.ranked`: DeepRoad's)."""
    from selforacle.study.kinds import study_kind

    def key(kind: str) -> float:
        auc = aucs[kind]
        return -auc if auc is not None and math.isfinite(auc) else math.inf

    ranked = [k for k in aucs if study_kind(k).ranked]
    return tuple(sorted(ranked, key=key)[:best] + [k for k in aucs if k not in ranked])


def run_closed_loop(study: StudyContext, monitors: dict[str, Any], loader: MonitorLoader) -> pd.DataFrame:
    """Drive what is missing of the closed-loop runs, store each finished one; returns `results(study)`.

    `monitors` are the study's monitors by kind (for the default choice and their names), `loader` what loads
    them again in a worker from the study's config."""
    from selforacle.data.recordings import frame_rate, read_log
    from selforacle.monitors.registry import display_name_of
    from selforacle.study.grid import count_episodes

    cfg = study.cfg
    action = check_action(cfg.closed_loop)
    fallback, takeover_s = cfg.closed_loop_fallback, float(cfg.closed_loop_takeover_s)
    label = action_label(action, fallback, takeover_s)
    kinds = tuple(cfg.closed_loop_monitors or chosen_monitors(study, monitors))
    missing = [k for k in kinds if k not in monitors and k not in REFERENCES]
    if missing:
        raise SelfOracleError(f"--healing-monitors {','.join(missing)}: not a monitor of this study (it has "
                              f"{','.join(monitors)}; references: {','.join(REFERENCES)})")
    study.log(f"closed loop ({label}): monitors {', '.join(kinds)} at epsilon "
              f"{', '.join(f'{e:g}' for e in cfg.closed_loop_epsilons)}")
    runs = [r for r in study.grid_runs() if cfg.closed_loop_models is None or r.model in cfg.closed_loop_models]
    open_root = study.out / "grid" / "recordings"
    for kind in kinds:  # one monitor and epsilon at a time, so that each one's time is its own
        for eps in cfg.closed_loop_epsilons:
            todo = [run for run in runs if not study.store.is_done(step_key(label, kind, eps, run.name))]
            if not todo:
                continue
            started = time.perf_counter()
            jobs = [({"target": str(run_dir(study.out, label, kind, eps, run.name)), "kind": kind,
                      "epsilon": float(eps), "healing_frames": int(cfg.healing), "action": action,
                      "model": run.model, "track": run.track, "condition": run.condition,
                      "direction": run.direction, "laps": cfg.laps, "max_seconds": cfg.max_seconds,
                      "seed": cfg.seed, "runtime": cfg.runtime, "fallback": fallback, "takeover_s": takeover_s,
                      "open_dir": str(open_root / run.name), "window": int(cfg.window),
                      "reaction": int(cfg.reaction), "config": cfg, "loader": loader},) for run in todo]
            study.run_jobs(jobs, _drive_healed, f"closed loop ({label}, {kind}, epsilon {eps:g})")
            for run in todo:
                target = run_dir(study.out, label, kind, eps, run.name)
                info = _read_json(target / "run.json")
                log, open_log = read_log(target), read_log(open_root / run.name)
                fps = frame_rate(log)
                open_info = _read_json(open_root / run.name / "run.json")
                obes, crashes = count_episodes(log)
                name = reference_name(kind) if kind in REFERENCES else display_name_of(monitors[kind])
                study.store.mark_done(step_key(label, kind, eps, run.name), **{
                    **info, "action": label, "kind": kind, "monitor": name, "epsilon": eps,
                    "model": run.model, "track": run.track, "condition": run.condition, "direction": run.direction,
                    "obes": obes, "crashes": crashes, "distance_m": distance_m(log, fps),
                    "open_misbehaviours": int(open_info["obes"]) + int(open_info["crashes"]),
                    "open_frames": len(open_log), "open_distance_m": distance_m(open_log, frame_rate(open_log)),
                    "fps": fps, "lead_s": lead_times(log, open_log, fps), **driven_counts(log),
                })
            study.log(f"closed loop ({label}): {kind} at epsilon {eps:g}, {len(todo)} runs in "
                      f"{time.perf_counter() - started:.0f} s")
    return results(study.store)


def reference_name(kind: str) -> str:
    """The report's name of a reference oracle ('FORESIGHT ORACLE')."""
    return f"{kind.upper()} ORACLE"


def lead_times(log: pd.DataFrame, open_log: pd.DataFrame, fps: float) -> list[float]:
    """For each open-loop misbehaviour whose frame the fallback drove in the closed-loop run: seconds from the start
    of the handover episode to that frame (frame numbers; exact up to the run's first handover)."""
    from selforacle.labels import episodes

    if "fallback" not in log or "healing" not in log:
        return []
    fallback, healing = log_flags(log, "fallback"), log_flags(log, "healing")
    starts, _ = episodes(healing)
    leads = []
    for t in episodes(pd.to_numeric(open_log["misbehaviour"], errors="coerce").fillna(0).to_numpy() > 0)[0]:
        if t < len(fallback) and fallback[t]:
            leads.append(float(t - starts[starts <= t].max()) / fps)
    return leads


def _read_json(path: Path) -> dict[str, Any]:
    return json.loads(Path(path).read_text())


#: Columns of `results`.
