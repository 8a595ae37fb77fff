"""The paper's grid of simulations: every driving model on every track under every condition (3 x 3 x 8 = 72).

Each run drives `laps` laps with the agent, records every frame (Udacity format plus the simulator's columns)
into OUT/recordings/<model>-<track>-<condition>/, and writes OUT/recordings/<...>/run.json when it finishes;
a later call skips runs with a run.json (resumable). Misbehaviour episodes are counted from the recording
(a rising edge of the `misbehaviour` column; a crash when `crashed` is set in the episode, else an OBE), so the
table does not depend on how the run was produced. The table goes to OUT/grid.csv and OUT/grid.md.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from tqdm import tqdm

from selforacle.control import Agent, Oracle, reset
from selforacle.data.recordings import read_log
from selforacle.fileio import atomic_write_csv, atomic_write_json, atomic_write_text
from selforacle.report.tables import GRID_COLUMNS
from selforacle.report.tables import grid_markdown as markdown_table
from selforacle.runtimes import check_runtime
from selforacle.sdc.agent import ModelAgent, OnnxAgent, load_agent
from selforacle.sdc.models import MODELS
from selforacle.sdc.weights import default_weights_path
from selforacle.sim.conditions import CONDITIONS, check_condition
from selforacle.sim.tracks import TRACKS, check_direction, check_track


@dataclass(frozen=True)
class GridRun:
    """One cell of the grid."""

    model: str
    track: str
    condition: str
    direction: str = "normal"

    @property
    def name(self) -> str:
        suffix = "" if self.direction == "normal" else f"-{self.direction}"
        model = re.sub(r"[^\w.+-]", "_", self.model)  # a file path or module:factory spec: one folder name
        track = self.track.replace(":", "")  # road:7 -> road7: a folder name on every file system
        return f"{model}-{track}-{self.condition}{suffix}"


def count_episodes(log: pd.DataFrame) -> tuple[int, int]:
    """(OBEs, crashes) in a recording's log: one episode per run of consecutive misbehaviour frames."""
    if "misbehaviour" not in log:
        return 0, 0
    flag = pd.to_numeric(log["misbehaviour"], errors="coerce").fillna(0).to_numpy() > 0
    crashed = (pd.to_numeric(log["crashed"], errors="coerce").fillna(0).to_numpy() > 0
               if "crashed" in log else np.zeros(len(log), dtype=bool))
    obes = crashes = 0
    start = None
    for i, on in enumerate(np.append(flag, False)):
        if on and start is None:
            start = i
        elif not on and start is not None:
            if crashed[start:i].any():
                crashes += 1
            else:
                obes += 1
            start = None
    return obes, crashes


#: The driving agent a worker process drove its last run with: (spec, runtime, weights' mtime, loader) -> agent.
_WORKER_AGENT: dict[tuple[Any, ...], Any] = {}


def _weights_mtime(spec: str) -> float | None:
    """The modification time of the weights file a driving-model spec loads (None for other specs)."""
    path = Path(spec) if Path(spec).is_file() else default_weights_path(spec) if spec in MODELS else None
    return path.stat().st_mtime if path is not None and path.is_file() else None


def worker_agent(spec: str, runtime: str) -> Agent:
    """The agent of `spec` on `runtime`, loaded (and exported to onnxruntime) once per worker process and reset
    before each run: a worker drives many runs of one model, and a reset agent of a built-in model (shipped or
    trained weights) or of an ONNX file steers as a new one does (tests/test_study_grid.py). Other agents
    (plugins, TorchScript: their networks may keep state of their own) load anew for each run."""
    key = (spec, runtime, _weights_mtime(spec), load_agent)
    agent = _WORKER_AGENT.get(key)
    if agent is None:
        agent = load_agent(spec, runtime=runtime)
        if not (isinstance(agent, OnnxAgent) or isinstance(agent, ModelAgent) and agent.name in MODELS):
            return agent
        _WORKER_AGENT.clear()  # one driving model in memory at a time
        _WORKER_AGENT[key] = agent
    reset(agent)
    return agent


def drive(agent: Agent, track: str, condition: str, direction: str, laps: int, out_dir: Path, *,
          max_seconds: float | None = None, seed: int = 0, oracle: Oracle | None = None, healing: str = "none",
          **options: Any) -> dict[str, Any]:
    """Drive `laps` laps with `agent` and record them into `out_dir` (the simulator's `run_simulation`, which
    takes `options` too: fallback, takeover_s, images); with an `oracle` and a `healing` action, the closed loop
    of `selforacle.study.closed_loop`."""
    from selforacle.sim.runner import run_simulation

    summary = run_simulation(track, condition, laps, agent, out_dir, direction=direction, max_seconds=max_seconds,
                             seed=seed, progress=False, oracle=oracle, healing=healing, **options)
    return summary.to_dict()


def plan(models: Sequence[str] = tuple(MODELS), tracks: Sequence[str] = TRACKS,
         conditions: Sequence[str] = CONDITIONS, directions: Sequence[str] = ("normal",)) -> list[GridRun]:
    """The runs of a (possibly restricted) grid, in model, track, condition order; names are checked."""
    for m in models:
        if m not in MODELS and not Path(m).is_file():
            load_agent(m)  # raises the right error
    tracks = [check_track(t) for t in tracks]
    for c in conditions:
        check_condition(c)
    for d in directions:
        check_direction(d)
    return [GridRun(m, t, c, d) for m in models for t in tracks for c in conditions for d in directions]


def run_grid(out: str | os.PathLike, runs: Sequence[GridRun], *, laps: int = 2, max_seconds: float | None = None,
             seed: int = 0, progress: bool = True,
             agent_factory: Callable[[str], Any] | None = None, runtime: str = "torch") -> pd.DataFrame:
    """Drive every run not yet finished, then write grid.csv / grid.md over all finished runs of `runs`.

    Each run's agent comes from `agent_factory(spec)`, by default `worker_agent(spec, runtime)` (`runtime`: where
    the driving network runs, one of `selforacle.runtimes.RUNTIMES`; ignored with an `agent_factory`): every run
    starts from a new or reset agent, so its log does not depend on the runs driven before it.
    """
    check_runtime(runtime)
    out = Path(out)
    rec_root = out / "recordings"
    rec_root.mkdir(parents=True, exist_ok=True)
    factory = agent_factory or (lambda spec: worker_agent(spec, runtime))
    bar = tqdm(runs, desc="grid", unit="run", disable=not progress)
    for run in bar:
        target = rec_root / run.name
        marker = target / "run.json"
        if marker.is_file():
            continue
        bar.set_postfix_str(run.name)
        agent = factory(run.model)
        partial = rec_root / f".{run.name}.partial"
        shutil.rmtree(partial, ignore_errors=True)
        started = time.perf_counter()
        result = drive(agent, run.track, run.condition, run.direction, laps, partial,
                       max_seconds=max_seconds, seed=seed)
        shutil.rmtree(target, ignore_errors=True)
        os.replace(partial, target)
        log = read_log(target)
        obes, crashes = count_episodes(log)
        atomic_write_json(marker, {
            "model": run.model, "track": run.track, "condition": run.condition, "direction": run.direction,
            "laps": laps, "frames": len(log), "obes": obes, "crashes": crashes,
            "laps_completed": result.get("laps"), "runner_obes": result.get("obes"),
            "runner_crashes": result.get("crashes"), "wall_seconds": round(time.perf_counter() - started, 1),
            "sim_seconds": float(log["time_s"].iloc[-1]) if "time_s" in log else None,
        })
    table = collect_table(out, runs)
    atomic_write_csv(out / "grid.csv", table)
    atomic_write_text(out / "grid.md", markdown_table(table))
    return table


def collect_table(out: Path, runs: Sequence[GridRun]) -> pd.DataFrame:
    """One row per finished run of `runs` (those with a run.json)."""
    rows = []
    for run in runs:
        marker = out / "recordings" / run.name / "run.json"
        if not marker.is_file():
            continue
        info = json.loads(marker.read_text())
        rows.append({"model": run.model, "track": run.track, "condition": run.condition, "direction": run.direction,
                     "laps": info["laps"], "frames": info["frames"],
                     "seconds": info.get("sim_seconds") or math.nan, "obes": info["obes"],
                     "crashes": info["crashes"], "misbehaviours": info["obes"] + info["crashes"],
                     "recording": f"recordings/{run.name}"})
    return pd.DataFrame(rows, columns=list(GRID_COLUMNS))
