"""The whole study in one resumable command: collect nominal data, train the monitors, run the 72 simulations,
score every frame with every monitor, evaluate, report.

Every step records itself in the SQLite results store (`steps` table) in the same transaction as its results,
and every file it writes is renamed into place when complete, so a rerun after a kill skips what is finished
and recomputes nothing that is stored. Simulations run in parallel on local worker processes.

Layout of OUT: data/collect-<track>/ (nominal recordings), monitors/<kind>.pt, grid/recordings/<run>/ (the
dataset: one Udacity-format recording per simulation), grid/grid.md, results.sqlite, scores/<monitor>.csv
(SCORES.csv files that `selforacle evaluate` reads), report/report.md with its plots, datasheet.md.
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from selforacle.data.recordings import load_frames, read_recording
from selforacle.evaluation.executors import make_executor
from selforacle.evaluation.store import ResultsStore

MONITOR_KINDS = ("sae", "dae", "cae", "vae", "lstm", "deeproad")


def _study_choices() -> tuple[str, ...]:
    from selforacle.evaluation.whitebox_study import DERIVED_KINDS, WHITEBOX_KINDS

    return (*MONITOR_KINDS, *WHITEBOX_KINDS, *DERIVED_KINDS)


#: Every name `--monitors` accepts: the autoencoders and DeepRoad, the white-box kinds, the trend variants.
STUDY_MONITORS = _study_choices()


@dataclass
class StudyConfig:
    """What the study runs; `quick()` gives the reduced study of the demo and the smoke test."""

    out: Path
    models: tuple[str, ...] = ("dave2", "epoch", "chauffeur")
    tracks: tuple[str, ...] = ("lake", "jungle", "mountain")
    conditions: tuple[str, ...] | None = None  # None: the paper's eight
    monitors: tuple[str, ...] = MONITOR_KINDS
    laps: int = 2
    collect_laps: int = 2
    max_seconds: float | None = None
    workers: int = 2
    #: Where collection and simulation jobs run: 'local' worker processes or 'ray' (see executors.py).
    executor: str = "local"
    address: str | None = None
    vgg_weights: str | None = None
    deeproad_standin: str | None = None
    monitor_epochs: dict[str, int] = field(default_factory=dict)
    #: Training samples drawn per epoch by each autoencoder (None: all); bounds training time on the full data.
    samples_per_epoch: int | None = 6000
    side_cameras: bool = True
    window: int = 30
    reaction: int = 50
    healing: int = 60
    #: Frames between the two means a trend variant (<kind>-trend) compares.
    trend_horizon: int = 60
    seed: int = 0
    quick: bool = False

    @classmethod
    def quick_config(cls, out: Path, **overrides: Any) -> StudyConfig:
        """One track, one short lap per run, few monitor epochs: minutes on two cores."""
        base = {"tracks": ("lake",), "laps": 1, "collect_laps": 1, "max_seconds": 45.0, "quick": True,
                "samples_per_epoch": None,
                "side_cameras": False,
                "monitor_epochs": {"sae": 8, "dae": 6, "cae": 4, "vae": 6, "lstm": 3}}
        return cls(out=Path(out), **{**base, **overrides})

    def conditions_or_all(self) -> tuple[str, ...]:
        from selforacle.sim.conditions import CONDITIONS

        return tuple(self.conditions or CONDITIONS)


def _simulate(grid_out: str, model: str, track: str, condition: str, laps: int, max_seconds: float | None,
              seed: int) -> str:
    """Worker: drive one grid cell (skipped when its recording is finished)."""
    import torch

    from selforacle.sdc.grid import GridRun, run_grid

    torch.set_num_threads(1)
    run_grid(grid_out, [GridRun(model, track, condition)], laps=laps, max_seconds=max_seconds, seed=seed,
             progress=False)
    return f"{model}-{track}-{condition}"


def _collect(out_dir: str, track: str, laps: int, seed: int) -> str:
    """Worker: nominal training data of one track, both directions, into a folder renamed when complete."""
    from selforacle.sim.runner import collect

    final = Path(out_dir)
    partial = final.with_name(f".{final.name}.partial")
    shutil.rmtree(partial, ignore_errors=True)
    collect(track, laps, partial, direction="both", seed=seed, progress=False)
    os.replace(partial, final)
    return track


class Study:
    """Runs the steps of a `StudyConfig`, skipping those the store says are done."""

    def __init__(self, config: StudyConfig, *, log=print) -> None:
        self.cfg = config
        from selforacle.evaluation.whitebox_study import check_study_monitors

        check_study_monitors(tuple(config.monitors))  # a trend without its base kind: refused before any work
        # built (and its arguments checked) once, before anything is written
        self.executor = make_executor(config.executor, workers=config.workers, address=config.address)
        self.out = Path(config.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.store = ResultsStore(self.out / "results.sqlite")
        self.log = log
        self.timings: dict[str, float] = {}

    # -- helpers ----------------------------------------------------------------------------------------
    def _timed(self, name: str, func, *args) -> Any:
        started = time.perf_counter()
        result = func(*args)
        elapsed = time.perf_counter() - started
        self._add_seconds(f"time/{name}", elapsed)
        self.timings[name] = elapsed
        return result

    def _add_seconds(self, key: str, seconds: float) -> None:
        """Accumulate seconds in the `key` step over sessions (a step's time, a monitor's training or scoring)."""
        previous = (self.store.step_info(key) or {}).get("seconds", 0.0)
        self.store.mark_done(key, seconds=previous + seconds)

    def _pool(self, jobs: list[tuple], func, desc: str) -> None:
        if jobs:
            self.executor.run(func, jobs, desc)

    @property
    def collect_dirs(self) -> list[Path]:
        return [self.out / "data" / f"collect-{t}" for t in self.cfg.tracks]

    def grid_runs(self) -> list:
        from selforacle.sdc.grid import plan

        return plan(self.cfg.models, self.cfg.tracks, self.cfg.conditions_or_all())

    # -- steps --------------------------------------------------------------------------------------------
    def collect(self) -> None:
        """Nominal training data of every track (the expert, both directions, three cameras)."""
        jobs = [(str(d), t, self.cfg.collect_laps, self.cfg.seed)
                for d, t in zip(self.collect_dirs, self.cfg.tracks, strict=True) if not d.is_dir()]
        self._pool(jobs, _collect, "collect nominal data")

    def monitor_specs(self) -> dict[str, dict[str, Any]]:
        """Constructor parameters of every monitor the study trains (DeepRoad skipped without weights/stand-in)."""
        from selforacle.evaluation.whitebox_study import DERIVED_KINDS, WHITEBOX_KINDS

        specs: dict[str, dict[str, Any]] = {}
        for kind in self.cfg.monitors:
            if kind in WHITEBOX_KINDS or kind in DERIVED_KINDS:
                continue  # trained per driving model / derived: train_extra_monitors
            params: dict[str, Any] = {"seed": self.cfg.seed}
            if kind == "deeproad":
                from selforacle.monitors.deeproad import study_params

                extra = study_params(self.cfg.vgg_weights, self.cfg.deeproad_standin, quick=self.cfg.quick)
                if extra is None:
                    self.log("notice: DeepRoad skipped: no --vgg-weights and no --deeproad-standin given")
                    continue
                params.update(extra)
            else:
                if kind in self.cfg.monitor_epochs:
                    params["epochs"] = self.cfg.monitor_epochs[kind]
                params["samples_per_epoch"] = self.cfg.samples_per_epoch
            specs[kind] = params
        return specs

    def train_monitors(self) -> dict[str, Any]:
        """Train (or reuse) every monitor on the collected nominal data, centre and side cameras."""
        from selforacle.monitors import load_monitor, make
        from selforacle.monitors.deeproad import display_name_of
        from selforacle.monitors.pipeline import load_training_frames

        monitors = {}
        for kind, params in self.monitor_specs().items():
            path = self.out / "monitors" / f"{kind}.pt"
            if not (path.is_file() and self.store.is_done(f"monitor/{kind}")):
                model = make(kind, **params)
                data = load_training_frames(model, self.collect_dirs, side_cameras=self.cfg.side_cameras and kind != "lstm")
                self.log(f"training {kind} on {len(data.frames)} centre frames"
                         f" (+{0 if data.side is None else len(data.side)} side-camera)")
                started = time.perf_counter()
                model.fit(data.frames, data.groups, extra_training=data.side, progress=True)
                fit_s = time.perf_counter() - started
                model.save(path)
                with self.store.transaction():
                    self._add_seconds(f"cost/train/{display_name_of(model)}", fit_s)
                    self.store.put_monitor(display_name_of(model), kind, file=str(path), params=model.get_params(),
                                           gamma=model.gamma_.to_dict(), filter_k=model.filter_k_)
                    self.store.mark_done(f"monitor/{kind}", name=display_name_of(model))
            monitors[kind] = load_monitor(path)
        return self.train_extra_monitors(monitors)

    def train_extra_monitors(self, monitors: dict[str, Any]) -> dict[str, Any]:
        """The white-box kinds (one monitor per driving model) and the trend variants (derived), in --monitors order."""
        from selforacle.evaluation.whitebox_study import (
            COMBO,
            COMBO_PARTS,
            TREND_KINDS,
            TREND_SUFFIX,
            WHITEBOX_KINDS,
            Combination,
            check_study_monitors,
            train_whitebox,
            trend_variant,
        )

        check_study_monitors(tuple(self.cfg.monitors))
        for kind in self.cfg.monitors:
            if kind in WHITEBOX_KINDS:
                monitors[kind] = train_whitebox(self, kind)
        ordered = {k: monitors[k] for k in self.cfg.monitors if k in monitors}
        for kind in self.cfg.monitors:
            if kind in TREND_KINDS and kind[: -len(TREND_SUFFIX)] in ordered:
                ordered[kind] = trend_variant(kind, ordered[kind[: -len(TREND_SUFFIX)]], self.cfg.trend_horizon)
        if COMBO in self.cfg.monitors and all(p in ordered for p in COMBO_PARTS):
            ordered[COMBO] = Combination(*(ordered[p] for p in COMBO_PARTS))
        return {k: ordered[k] for k in self.cfg.monitors if k in ordered}

    def simulate(self) -> pd.DataFrame:
        """The grid of simulations, in parallel; returns the grid table (OBEs, crashes per run)."""
        from selforacle.sdc.grid import run_grid

        grid_out = self.out / "grid"
        runs = self.grid_runs()
        jobs = [(str(grid_out), r.model, r.track, r.condition, self.cfg.laps, self.cfg.max_seconds, self.cfg.seed)
                for r in runs if not (grid_out / "recordings" / r.name / "run.json").is_file()]
        self._pool(jobs, _simulate, "simulations")
        return run_grid(grid_out, runs, laps=self.cfg.laps, max_seconds=self.cfg.max_seconds, progress=False)

    def ground_truth(self) -> dict[str, int]:
        """Store each run's frames and misbehaviour flags (once); returns run name -> setting id."""
        ids = {}
        for run in self.grid_runs():
            key = f"frames/{run.name}"
            if self.store.is_done(key):
                ids[run.name] = self.store.setting_id(run.model, run.track, run.condition, run.direction)
                continue
            log = read_recording(self.out / "grid" / "recordings" / run.name).log
            fps = frame_rate(log)
            with self.store.transaction():
                sid = self.store.put_setting(run.model, run.track, run.condition, run.direction, fps=fps,
                                             recording=f"grid/recordings/{run.name}", frames=len(log))
                self.store.put_frames(sid, log["frame"].to_numpy(), log["misbehaviour"].to_numpy(),
                                      crashed=log["crashed"].to_numpy(), obe=log["obe"].to_numpy(),
                                      intensity=log["intensity"].to_numpy())
                self.store.mark_done(key)
            ids[run.name] = sid
        return ids

    def score(self, monitors: dict[str, Any], ids: dict[str, int]) -> None:
        """Every monitor's error on every frame of every run; frames decoded once per preprocessing."""
        from selforacle.evaluation.whitebox_study import DERIVED_KINDS, monitor_for_run
        from selforacle.monitors.deeproad import display_name_of

        run_models = {r.name: r.model for r in self.grid_runs()}
        derived = {k: m for k, m in monitors.items() if k in DERIVED_KINDS}
        monitors = {k: m for k, m in monitors.items() if k not in DERIVED_KINDS}
        names = {kind: display_name_of(m) for kind, m in monitors.items()}
        todo = [(run, sid) for run, sid in ids.items()
                if any(not self.store.is_done(f"score/{names[k]}/{run}") for k in monitors)]
        for run, sid in tqdm(todo, desc="scoring", unit="run"):
            rec = read_recording(self.out / "grid" / "recordings" / run)
            frames = rec.log["frame"].to_numpy()
            pending = {k: m for k, m in monitors.items() if not self.store.is_done(f"score/{names[k]}/{run}")}
            for kinds in preprocessing_groups(pending):
                started = time.perf_counter()
                prepared, kept, _ = load_frames(rec, transform=monitors[kinds[0]].preprocess)
                decode_s = time.perf_counter() - started
                for kind in kinds:
                    loss = np.full(len(rec), np.nan)
                    started = time.perf_counter()
                    loss[kept] = monitor_for_run(monitors[kind], run_models[run]).score(prepared)
                    score_s = time.perf_counter() - started
                    with self.store.transaction():
                        self._add_seconds(f"cost/score/{names[kind]}", score_s)
                        self._add_seconds(f"cost/decode/{names[kind]}", decode_s / len(kinds))  # a shared decode, split
                        self.store.put_distances(sid, names[kind], frames, loss)
                        self.store.mark_done(f"score/{names[kind]}/{run}")
                del prepared
        self.score_derived(derived, monitors, ids, run_models)

    def score_derived(self, derived: dict[str, Any], monitors: dict[str, Any], ids: dict[str, int],
                      run_models: dict[str, str]) -> None:
        """Trend variants and the combination: each run's values from other kinds' stored values (no frame decoded)."""
        from selforacle.evaluation.whitebox_study import COMBO, COMBO_PARTS, TREND_SUFFIX, derived_losses
        from selforacle.monitors.deeproad import display_name_of

        everything = {**monitors, **derived}
        for kind, variant in sorted(derived.items(), key=lambda item: item[0] == COMBO):  # combo after its parts
            name = display_name_of(variant)
            parts = COMBO_PARTS if kind == COMBO else (kind[: -len(TREND_SUFFIX)],)
            part_names = [display_name_of(everything[p]) for p in parts]
            for run, sid in ids.items():
                if self.store.is_done(f"score/{name}/{run}"):
                    continue
                stored = [self.store.scores(p, [sid]) for p in part_names]
                started = time.perf_counter()
                values = [s["loss"].to_numpy() for s in stored]
                if kind == COMBO:
                    loss = variant.losses(*values)
                else:
                    loss = derived_losses(variant, everything[parts[0]], run_models[run], values[0])
                stored = stored[0]
                with self.store.transaction():
                    self._add_seconds(f"cost/score/{name}", time.perf_counter() - started)
                    self.store.put_distances(sid, name, stored["frame"].to_numpy(), loss)
                    self.store.mark_done(f"score/{name}/{run}")

    def run(self) -> Path:
        """All steps, then the report; returns the report's path."""
        from selforacle.evaluation.report import write_report

        started = time.perf_counter()
        self._timed("collect", self.collect)
        monitors = self._timed("train monitors", self.train_monitors)
        grid = self._timed("simulations", self.simulate)
        ids = self._timed("ground truth", self.ground_truth)
        self._timed("scoring", self.score, monitors, ids)
        report = self._timed("evaluation and report", write_report, self, monitors, grid)
        self.log(f"study finished in {time.perf_counter() - started:.0f} s this session")
        return report

    def config_summary(self) -> dict[str, Any]:
        data = asdict(self.cfg)
        data["out"] = str(self.cfg.out)
        data["conditions"] = list(self.cfg.conditions_or_all())
        return data


def preprocessing_groups(monitors: dict[str, Any]) -> list[list[str]]:
    """Monitor kinds grouped by identical preprocessing, so each group shares one decode of a recording."""
    groups: dict[tuple, list[str]] = {}
    for kind, m in monitors.items():
        groups.setdefault((type(m).preprocess, m.preprocessing, getattr(m, "input_size", None)), []).append(kind)
    return list(groups.values())


def frame_rate(log: pd.DataFrame) -> float:
    """Frames per second of a recording, from its time_s column (12 when it has none)."""
    if "time_s" not in log or len(log) < 2:
        return 12.0
    dt = np.diff(pd.to_numeric(log["time_s"], errors="coerce").to_numpy())
    dt = dt[np.isfinite(dt) & (dt > 0)]
    return float(1.0 / np.median(dt)) if len(dt) else 12.0


def run_study(config: StudyConfig, log=print) -> Path:
    """Run (or resume) a study; returns the path of its report."""
    return Study(config, log=log).run()


def parse_list(value: str | None, valid: Sequence[str], what: str) -> tuple[str, ...] | None:
    """'a,b' -> ('a', 'b'), each checked against `valid`."""
    from selforacle.errors import UnknownIdError

    if value is None:
        return None
    items = tuple(v.strip() for v in value.split(",") if v.strip())
    for item in items:
        if item not in valid:
            raise UnknownIdError(what, item, tuple(valid))
    return items
