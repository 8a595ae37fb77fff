"""The study's jobs: what a worker process runs (collect a track's nominal data, drive a grid run, train a
group of monitors, score a run) and the helpers they share with the orchestrator. Each job writes its results
into the folder and the store in one transaction, so a killed job leaves nothing half-done."""

from __future__ import annotations

import logging
import os
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from selforacle.data.recordings import load_frames_shared, read_recording
from selforacle.evaluation.step_keys import cost_key, monitor_key, score_key
from selforacle.evaluation.store import ResultsStore
from selforacle.restarts import restart_segments


def _simulate(grid_out: str, model: str, track: str, condition: str, laps: int, max_seconds: float | None,
              seed: int, runtime: str = "torch") -> str:
    """Worker: drive one grid cell (skipped when its recording is finished), the driving model on `runtime`."""
    import torch

    from selforacle.study.grid import GridRun, run_grid

    torch.set_num_threads(1)
    run_grid(grid_out, [GridRun(model, track, condition)], laps=laps, max_seconds=max_seconds, seed=seed,
             progress=False, runtime=runtime)
    return f"{model}-{track}-{condition}"


def _collect(part_dir: str, track: str, direction: str, laps: int, seed: int) -> str:
    """Worker: one direction of a track's nominal training data, into a folder renamed when complete."""
    from selforacle.sim.runner import both_directions_seed, collect

    final = Path(part_dir)
    partial = final.with_name(f"{final.name}.partial")
    shutil.rmtree(partial, ignore_errors=True)
    collect(track, laps, partial, direction=direction, seed=both_directions_seed(seed, direction), progress=False)
    os.replace(partial, final)
    return f"{track}/{direction}"


def collect_part(collect_dir: Path, direction: str) -> Path:
    """Where one direction of a track's collection is written before the two are joined."""
    return collect_dir.with_name(f".{collect_dir.name}-{direction}")


def join_collection(collect_dir: Path) -> None:
    """The track's folder from its two direction parts, normal laps first: the recording one job driving both
    directions writes (`sim.runner.collect(direction='both')`); the parts are removed once it is in place."""
    from selforacle.data.recordings import concatenate_recordings
    from selforacle.sim.tracks import DIRECTIONS

    parts = [collect_part(collect_dir, d) for d in DIRECTIONS]
    partial = collect_dir.with_name(f".{collect_dir.name}.partial")
    shutil.rmtree(partial, ignore_errors=True)
    concatenate_recordings(parts, partial)
    os.replace(partial, collect_dir)
    for part in parts:
        shutil.rmtree(part)


def monitor_file(out: Path, name: str) -> Path:
    """Where a study keeps monitor `name` ('sae', a white-box kind's 'mcdropout-dave2'): OUT/monitors/<name>.pt."""
    return out / "monitors" / f"{name}.pt"


def is_trained(store: ResultsStore, out: Path, name: str) -> bool:
    """Whether the monitor file of `name` exists and the store marks its training done."""
    return monitor_file(out, name).is_file() and store.is_done(monitor_key(name))


def train_group(store: ResultsStore, out: Path, specs: list[tuple[str, dict[str, Any]]], collect_dirs: list[Path],
                side_cameras: bool, log: Callable[[str], Any], *, progress: bool = False) -> None:
    """Fit, save and register each monitor of `specs` (kind, constructor parameters) not yet done; the training
    frames are decoded once for the group (its monitors share their preprocessing)."""
    from selforacle.monitors import make
    from selforacle.monitors.pipeline import load_training_frames
    from selforacle.monitors.registry import display_name_of

    data = None
    for kind, params in specs:
        if is_trained(store, out, kind):
            continue
        path = monitor_file(out, kind)
        model = make(kind, **params)
        if data is None:
            data = load_training_frames(model, collect_dirs, side_cameras=side_cameras)
        log(f"training {kind} on {len(data.frames)} centre frames"
            f" (+{0 if data.side is None else len(data.side)} side-camera)")
        started = time.perf_counter()
        model.fit(data.frames, data.groups, extra_training=data.side, progress=progress)
        fit_s = time.perf_counter() - started
        model.save(path)
        name = display_name_of(model)
        with store.transaction():
            store.add_seconds(cost_key("train", name), fit_s)
            store.put_monitor(name, kind, file=str(path), params=model.get_params(), provenance=model.provenance_,
                              gamma=model.gamma_.to_dict(), filter_k=model.filter_k_)
            store.mark_done(monitor_key(kind), name=name)


def _train_group(out_dir: str, specs: list[tuple[str, dict[str, Any]]], collect_dirs: list[str],
                 side_cameras: bool) -> str:
    """Worker: `train_group` on one thread, beside the simulations."""
    import torch

    torch.set_num_threads(1)
    out = Path(out_dir)
    with ResultsStore(out / "results.sqlite") as store:
        train_group(store, out, specs, [Path(d) for d in collect_dirs], side_cameras,
                    logging.getLogger(__name__).info)
    return ",".join(kind for kind, _ in specs)


def _study_job(step: str, *args: Any) -> str:
    """Worker: one job of the shared training-and-simulation pool ('train' or 'simulate')."""
    return {"train": _train_group, "simulate": _simulate}[step](*args)


#: Monitors loaded by this worker process, by (file, runtime) -> (mtime, monitor): a worker scores many runs.
_LOADED: dict[tuple[str, str], tuple[float, Any]] = {}


def _cached_monitor(path: str, runtime: str = "torch") -> Any:
    """The monitor file, loaded once per worker and set up for batched scoring on `runtime`."""
    from selforacle.monitors import load_monitor
    from selforacle.monitors.onnx_scoring import with_scoring_runtime

    mtime = os.path.getmtime(path)
    cached = _LOADED.get((path, runtime))
    if cached is None or cached[0] != mtime:
        cached = _LOADED[(path, runtime)] = (mtime, with_scoring_runtime(load_monitor(path), runtime))
    return cached[1]


def _score_run(out_dir: str, run: str, setting_id: int,
               monitor_files: list[tuple[str, str, tuple[float, float] | None]], runtime: str = "torch") -> str:
    """Worker: score one grid recording with the named monitor files (on `runtime`) and store the losses; a file
    with a scale (a, b) stores (loss - a) / b (a white-box kind's common scale over driving models)."""
    import torch

    torch.set_num_threads(1)
    out = Path(out_dir)
    with ResultsStore(out / "results.sqlite") as store:
        score_run(store, out / "grid" / "recordings" / run, setting_id,
                  {name: _cached_monitor(path, runtime) for name, path, _ in monitor_files},
                  scales={name: scale for name, _, scale in monitor_files if scale is not None})
    return run


def score_run(store: ResultsStore, recording: Path, setting_id: int, monitors: dict[str, Any],
              scales: dict[str, tuple[float, float]] | None = None) -> None:
    """Score one recording with every monitor not yet done for it and store each one's losses with its cost.

    Each frame is decoded once; monitors with the same preprocessing and the same scored frames share one
    prepared copy, and a strided monitor (DeepRoad, the white-box kinds) has only the frames it reads decoded
    and prepared (`score_mask`, `score_rows`). `scales` maps a
    name to (a, b): its losses are stored as (loss - a) / b.
    """
    scales = scales or {}
    run = recording.name
    pending = {name: m for name, m in monitors.items() if not store.is_done(score_key(name, run))}
    if not pending:
        return
    rec = read_recording(recording)
    groups = restart_segments(rec.log.get("misbehaviour"), len(rec))  # a restart begins a new stream
    masks = {name: m.score_mask(groups) for name, m in pending.items()}
    shared: dict[tuple, list[str]] = {}
    for name, m in pending.items():
        key = (preprocessing_key(m), masks[name].tobytes())
        shared.setdefault(key, []).append(name)
    needs = {str(i): (pending[names[0]].preprocess, masks[names[0]]) for i, names in enumerate(shared.values())}
    started = time.perf_counter()
    prepared = load_frames_shared(rec, needs)
    decode_share = (time.perf_counter() - started) / len(pending)
    frames = rec.log["frame"].to_numpy()
    for i, names in enumerate(shared.values()):
        batch, rows = prepared[str(i)]
        for name in names:
            started = time.perf_counter()
            loss = pending[name].score_rows(batch, rows, groups)
            if name in scales:
                a, b = scales[name]
                loss = (loss - a) / b
            score_s = time.perf_counter() - started
            with store.transaction():
                store.add_seconds(cost_key("score", name), score_s)
                store.add_seconds(cost_key("decode", name), decode_share)
                store.put_distances(setting_id, name, frames, loss)
                store.mark_done(score_key(name, run))


def preprocessing_key(monitor: Any) -> tuple:
    """Equal for monitors whose `preprocess` gives the same prepared frame."""
    return (type(monitor).preprocess, monitor.preprocessing, getattr(monitor, "input_size", None))
