"""The whole study in one resumable command: collect nominal data, train the monitors, run the 72 simulations,
score every frame with every monitor, evaluate, report.

Every step records itself in the SQLite results store (`steps` table) in the same transaction as its results,
and every file it writes is renamed into place when complete, so a rerun after a kill skips what is finished
and recomputes nothing that is stored. Simulations run in parallel on local worker processes (the jobs they
run are in `selforacle.study.jobs`).

Layout of OUT: data/collect-<track>/ (nominal recordings), monitors/<kind>.pt, grid/recordings/<run>/ (the
dataset: one Udacity-format recording per simulation), grid/grid.md, results.sqlite, scores/<monitor>.csv
(SCORES.csv files that `selforacle evaluate` reads), report/report.md and report/report.html with
their plots (rendered from the stored results by `selforacle.report`; `selforacle report OUT` renders again),
datasheet.md.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import pandas as pd

from selforacle.data.recordings import frame_rate, read_recording
from selforacle.errors import DataError
from selforacle.evaluation.step_keys import (
    FRESH_TRACKS,
    frames_key,
    score_key,
    time_key,
)
from selforacle.evaluation.store import ResultsStore
from selforacle.evaluation.study_results import Labelling
from selforacle.logs import show_progress
from selforacle.study.config import StudyConfig
from selforacle.study.executors import make_executor
from selforacle.study.jobs import (
    _collect,
    _score_run,
    _simulate,
    _study_job,
    collect_part,
    is_trained,
    join_collection,
    monitor_file,
    preprocessing_key,
    train_group,
)

#: What a study's store records of an invocation made from Python.
API_COMMAND = "selforacle.study.run_study (Python)"


class Study:
    """Runs the steps of a `StudyConfig`, skipping those the store says are done."""

    def __init__(self, config: StudyConfig, *, log: Callable[[str], Any] | None = None,
                 command: str | None = None) -> None:
        self.cfg = config
        from selforacle.study.kinds import check_study_monitors

        check_study_monitors(config.monitors_or_default())  # a trend without its base kind: refused before any work
        # built (and its arguments checked) once, before anything is written
        self.executor = make_executor(config.executor, workers=config.workers, address=config.address)
        self.out = Path(config.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.store = ResultsStore(self.out / "results.sqlite")
        self.log = log or logging.getLogger(__name__).info  # the CLI shows info lines on stderr (-q: none)
        self.timings: dict[str, float] = {}
        self.command = command or API_COMMAND
        self.check_fresh_tracks()
        if config.forecaster_data:  # a wrong folder fails now, not after the simulations
            from selforacle.study.forecasting import other_study_runs

            other_study_runs(config.forecaster_data, config.models, self.out)

    # -- helpers ----------------------------------------------------------------------------------------
    def timed(self, name: str, func: Callable[..., Any], *args: Any) -> Any:
        """`func(*args)`, its wall time added to the store's step time `name` (the report's time per step)."""
        started = time.perf_counter()
        result = func(*args)
        elapsed = time.perf_counter() - started
        self.store.add_seconds(time_key(name), elapsed)
        self.timings[name] = elapsed
        return result

    def monitor_file(self, name: str) -> Path:
        """This study's file of monitor `name` (see `monitor_file`)."""
        return monitor_file(self.out, name)

    def is_trained(self, name: str) -> bool:
        """Whether this study's monitor file `name` is trained (see `is_trained`)."""
        return is_trained(self.store, self.out, name)

    def run_jobs(self, jobs: list[tuple], func: Callable[..., Any], desc: str) -> None:
        """Run `func(*job)` for every job on the study's executor (nothing without jobs)."""
        if jobs:
            self.executor.run(func, jobs, desc)


    def check_fresh_tracks(self) -> None:
        """Keep the fresh roads a folder was started with: DataError (exit 2) when they overlap the training tracks
        or differ from those of the folder's first invocation."""
        fresh, tracks = tuple(self.cfg.test_tracks), tuple(self.cfg.tracks)
        if set(fresh) & set(tracks):
            raise DataError(f"--test-tracks {','.join(sorted(set(fresh) & set(tracks)))} also in --tracks: a "
                            "fresh road is never trained on")
        info = self.store.step_info(FRESH_TRACKS)
        if info is None:
            self.store.mark_done(FRESH_TRACKS, tracks=list(fresh))
        elif tuple(info.get("tracks", ())) != fresh:
            raise DataError(f"{self.out} was started with --test-tracks {','.join(info.get('tracks', ())) or '(none)'}"
                            f", not {','.join(fresh) or '(none)'}: resume it with those, or start a new folder")

    @property
    def collect_dirs(self) -> list[Path]:
        """The nominal training data: the training tracks' only (fresh roads are never trained on)."""
        return [self.out / "data" / f"collect-{t.replace(':', '')}" for t in self.cfg.tracks]

    def grid_runs(self) -> list:
        from selforacle.study.grid import plan

        return plan(self.cfg.models, self.cfg.all_tracks(), self.cfg.conditions_or_all())

    # -- steps --------------------------------------------------------------------------------------------
    def collect(self) -> None:
        """Nominal training data of every track (the expert, both directions, three cameras). Each direction is
        a job of its own, longest tracks first, so both workers stay busy; the two are then joined into the
        track's folder (`join_collection`)."""
        from selforacle.sim.tracks import DIRECTIONS, get_track

        pending = [(d, t) for d, t in zip(self.collect_dirs, self.cfg.tracks, strict=True) if not d.is_dir()]
        jobs = [(str(collect_part(d, direction)), t, direction, self.cfg.collect_laps, self.cfg.seed)
                for d, t in sorted(pending, key=lambda p: -get_track(p[1]).length) for direction in DIRECTIONS
                if not collect_part(d, direction).is_dir()]
        self.run_jobs(jobs, _collect, "collect nominal data")
        for d, _ in pending:
            join_collection(d)

    def monitor_specs(self) -> dict[str, dict[str, Any]]:
        """Constructor parameters of every monitor the study fits once on the nominal frames, from each kind's
        family (`Family.training_params`; a kind that takes VGG weights is skipped without them or a stand-in)."""
        from selforacle.study.families import family_of

        specs = {kind: family_of(kind).training_params(self, kind) for kind in self.cfg.monitors_or_default()}
        return {kind: params for kind, params in specs.items() if params is not None}

    def training_groups(self) -> list[tuple[list[tuple[str, dict[str, Any]]], bool]]:
        """The monitors still to train, grouped by what they train on (preprocessing, side cameras): each group
        decodes the training frames once. Largest groups first, so the longest jobs start first."""
        from selforacle.monitors import make
        from selforacle.study.kinds import study_kind

        groups: dict[tuple, list[tuple[str, dict[str, Any]]]] = {}
        for kind, params in self.monitor_specs().items():
            if self.is_trained(kind):
                continue
            side = self.cfg.side_cameras and study_kind(kind).side_cameras
            groups.setdefault((preprocessing_key(make(kind, **params)), side), []).append((kind, params))
        return sorted(((specs, key[1]) for key, specs in groups.items()), key=lambda g: -len(g[0]))

    def train_monitors(self) -> dict[str, Any]:
        """Train (or reuse) every monitor on the collected nominal data, centre and side cameras, in this process."""
        for specs, side in self.training_groups():
            train_group(self.store, self.out, specs, self.collect_dirs, side, self.log, progress=show_progress())
        return self.trained_monitors()

    def trained_monitors(self) -> dict[str, Any]:
        """Every monitor of the study that is fitted before scoring, loaded or fitted now (`Family.fitted`)."""
        return self.assemble_monitors(reload=False)

    def assemble_monitors(self, *, reload: bool) -> dict[str, Any]:
        """Each kind's monitor from its family, lower stages first (a derived kind after its parts), in --monitors
        order; `reload`: a finished study's (`Family.reloaded`, the cross-fitted kinds' included)."""
        from selforacle.study.families import family_of
        from selforacle.study.kinds import check_study_monitors

        wanted = self.cfg.monitors_or_default()
        check_study_monitors(wanted)
        families = {k: family_of(k) for k in wanted}
        monitors: dict[str, Any] = {}
        for kind in sorted(wanted, key=lambda k: families[k].stage):
            family = families[kind]
            monitor = (family.reloaded if reload else family.fitted)(self, kind, monitors)
            if monitor is not None:
                monitors[kind] = monitor
        return {k: monitors[k] for k in wanted if k in monitors}

    def train_and_simulate(self) -> tuple[dict[str, Any], pd.DataFrame]:
        """Monitor training and the simulations on the same workers: neither needs the other, so the long LSTM
        fit runs beside simulations instead of leaving a core idle (each job on one thread). With no simulation
        left (a resumed study), training runs in this process on all its threads instead. Returns the monitors
        (`trained_monitors`) and the grid table."""
        simulations = self.simulation_jobs()
        if not simulations:
            return self.train_monitors(), self.grid_table()
        jobs = [("train", str(self.out), specs, [str(d) for d in self.collect_dirs], side)
                for specs, side in self.training_groups()]
        jobs += [("simulate", *job) for job in simulations]
        self.run_jobs(jobs, _study_job, "monitors and simulations")
        return self.trained_monitors(), self.grid_table()

    def simulation_jobs(self) -> list[tuple]:
        """`_simulate` arguments of every grid run not yet finished."""
        grid_out = self.out / "grid"
        return [(str(grid_out), r.model, r.track, r.condition, self.cfg.laps, self.cfg.max_seconds, self.cfg.seed,
                 self.cfg.runtime) for r in self.grid_runs()
                if not (grid_out / "recordings" / r.name / "run.json").is_file()]

    def grid_table(self) -> pd.DataFrame:
        """The grid table (OBEs, crashes per run) over the finished runs, written as grid.csv / grid.md."""
        from selforacle.study.grid import run_grid

        return run_grid(self.out / "grid", self.grid_runs(), laps=self.cfg.laps, max_seconds=self.cfg.max_seconds,
                        progress=False)

    def simulate(self) -> pd.DataFrame:
        """The grid of simulations, in parallel; returns the grid table (OBEs, crashes per run)."""
        self.run_jobs(self.simulation_jobs(), _simulate, "simulations")
        return self.grid_table()

    def ground_truth(self) -> dict[str, int]:
        """Store each run's frames and misbehaviour flags (once); returns run name -> setting id."""
        ids = {}
        for run in self.grid_runs():
            key = frames_key(run.name)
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
        """Every monitor's error on every frame of every run, runs in parallel on the executor's workers; each
        recording is decoded once for all its monitors (see `score_run`), each with the file and scale its family
        gives (`Family.frame_source`). Then each family stores what it computes from the stored values
        (`Family.score_stored`: the cross-fitted kinds, then the derived ones)."""
        from selforacle.monitors.registry import display_name_of
        from selforacle.study.families import family_of

        run_models = {r.name: r.model for r in self.grid_runs()}
        families = {k: family_of(k) for k in self.cfg.monitors_or_default()}
        framed = {k: m for k, m in monitors.items() if families[k].scores_frames}
        jobs = []
        for run, sid in ids.items():
            pending = []
            for kind, monitor in framed.items():
                name = display_name_of(monitor)
                if not self.store.is_done(score_key(name, run)):
                    path, scale = families[kind].frame_source(self, kind, monitor, run_models[run])
                    pending.append((name, str(path), scale))
            if pending:
                jobs.append((str(self.out), run, sid, pending, self.cfg.runtime))
        self.run_jobs(jobs, _score_run, "scoring")
        for kind in sorted(families, key=lambda k: families[k].stage):
            made = families[kind].score_stored(self, kind, monitors, ids, run_models)
            if made is not None:
                monitors[kind] = made

    @property
    def labelling(self) -> Labelling:
        return Labelling(self.cfg.window, self.cfg.reaction, self.cfg.healing)

    def report(self, monitors: dict[str, Any], grid: pd.DataFrame) -> Path:
        """Evaluate every monitor and store the results (`compute_results`), then render the report from them
        (`selforacle.report`); returns the Markdown report's path."""
        from selforacle.evaluation.safety_cost import CURVE_EPSILONS
        from selforacle.evaluation.study_results import compute_results, monitor_info
        from selforacle.report import render_report

        infos = {kind: monitor_info(kind, m) for kind, m in monitors.items()}
        curve = {kind: monitor_info(kind, m, CURVE_EPSILONS).thetas for kind, m in monitors.items()}
        compute_results(self.store, self.out, infos, self.labelling, models=self.cfg.models, seed=self.cfg.seed,
                        grid=grid, config=self.config_summary(), curve_thetas=curve,
                        takeover_s=self.cfg.closed_loop_takeover_s, fresh_tracks=self.cfg.test_tracks,
                        workers=self.cfg.workers)
        return render_report(self.out)["md"]

    def run(self) -> Path:
        """All steps, then the report; returns the report's path."""
        started = time.perf_counter()
        self.store.add_invocation(self.command)
        self.timed("collect", self.collect)
        monitors, grid = self.timed("train monitors and simulations", self.train_and_simulate)
        ids = self.timed("ground truth", self.ground_truth)
        self.timed("scoring", self.score, monitors, ids)
        if self.cfg.closed_loop:
            from selforacle.study.closed_loop import run_closed_loop

            self.timed("closed loop", run_closed_loop, self, monitors, study_monitors)
        report = self.timed("evaluation and report", self.report, monitors, grid)
        self.log(f"study finished in {time.perf_counter() - started:.0f} s this session")
        return report

    def config_summary(self) -> dict[str, Any]:
        data = asdict(self.cfg)
        data["out"] = str(self.cfg.out)
        data["forecaster_data"] = [str(p) for p in self.cfg.forecaster_data]
        data["conditions"] = list(self.cfg.conditions_or_all())
        data["monitors"] = list(self.cfg.monitors_or_default())
        return data


def study_monitors(config: StudyConfig) -> dict[str, Any]:
    """Every monitor of the finished study at `config.out`, by kind (`Study.assemble_monitors`): what a closed-loop
    worker loads (the study is opened on a local executor; nothing is trained or written)."""
    from dataclasses import replace

    study = Study(replace(config, executor="local", workers=1), log=lambda text: None)
    try:
        return study.assemble_monitors(reload=True)
    finally:
        study.store.close()


def run_study(config: StudyConfig, log: Callable[[str], Any] | None = None, command: str | None = None) -> Path:
    """Run (or resume) a study; returns the path of its report. `command`: what the store records of this
    invocation (the CLI's command line; `API_COMMAND` by default)."""
    return Study(config, log=log, command=command).run()
