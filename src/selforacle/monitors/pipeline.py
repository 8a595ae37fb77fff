"""From recordings to a trained monitor and to per-frame scores: what `monitor train` / `monitor score` and the
study call. Frames are decoded in parallel and prepared as they are decoded, so memory holds only the
small prepared frames.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from selforacle.alarms import alarms
from selforacle.data.recordings import LoadReport, Recording, load_frames, read_recording
from selforacle.errors import DataError
from selforacle.monitors.base import Monitor
from selforacle.restarts import filtered, restart_segments

#: Columns of a SCORES.csv, in order (plus `misbehaviour` when the recording has it).
SCORE_COLUMNS = ("run", "frame", "image", "loss", "score", "alarm")


@dataclass
class TrainingFrames:
    """Prepared centre frames with their run index, optional side-camera frames, and what loading reported."""

    frames: np.ndarray
    groups: np.ndarray
    side: np.ndarray | None = None
    reports: dict[str, LoadReport] = field(default_factory=dict)


def load_training_frames(
    monitor: Monitor, dirs: Sequence[str | os.PathLike], *, side_cameras: bool = False, skip_bad: bool = False,
    fraction: tuple[float, float] = (0.0, 1.0),
) -> TrainingFrames:
    """Decode and prepare the centre frames of each recording (and the side cameras when chosen).

    `fraction` selects a contiguous part of every recording, e.g. (0, 0.7) for its first 70%.
    """
    recordings = [read_recording(d) for d in dirs]
    if not recordings:
        raise DataError("no recordings to train on")
    selections = []
    for rec in recordings:
        lo, hi = (int(round(len(rec) * f)) for f in fraction)
        selections.append((unique_rows(rec, range(lo, hi)), hi - lo))
    # one array for every recording's frames, filled as each is decoded: the peak is the result and one
    # recording, not the parts and their concatenation
    total = sum(len(rows) for rows, _ in selections)
    frames: np.ndarray | None = None
    groups = np.empty(total, dtype=np.int64)
    filled, side = 0, []
    reports: dict[str, LoadReport] = {}
    for g, (d, rec, (rows, selected)) in enumerate(zip(dirs, recordings, selections, strict=True)):
        f, _, report = load_frames(rec, transform=monitor.preprocess, skip_bad=skip_bad, rows=rows)
        if len(rows) < selected:
            report.notes.append(f"{selected - len(rows)} duplicated row(s) (same centre image) left out of training")
        reports[str(d)] = report
        if frames is None:
            frames = np.empty((total, *f.shape[1:]), dtype=f.dtype)
        frames[filled:filled + len(f)] = f  # a frame of another shape raises here, as concatenation did
        groups[filled:filled + len(f)] = g
        filled += len(f)
        del f
        if side_cameras:
            for cam in ("left", "right"):
                available = [i for i in rows if rec.log[f"{cam}_path"].iloc[i] is not None]
                if available:
                    s, _, _ = load_frames(rec, camera=cam, transform=monitor.preprocess, skip_bad=True, rows=available)
                    side.append(s)
    assert frames is not None  # load_frames gives each recording at least one frame or raises
    return TrainingFrames(frames[:filled], groups[:filled], np.concatenate(side) if side else None, reports)


def unique_rows(rec: Recording, rows: Sequence[int]) -> list[int]:
    """`rows` without those repeating an earlier row's centre image: a duplicate in the training part would also
    land in the calibration split and leak a training frame into the threshold fit."""
    seen: set[str] = set()
    kept = []
    for i in rows:
        path = rec.log["center_path"].iloc[i]
        key = str(path) if path is not None else f"row {i}"
        if key not in seen:
            seen.add(key)
            kept.append(i)
    return kept


def score_recording(
    monitor: Monitor, directory: str | os.PathLike, *, epsilon: float = 0.05, filter_k: int | None = None,
    skip_bad: bool = False,
) -> tuple[pd.DataFrame, LoadReport]:
    """Score every centre frame of one recording, in recording order.

    Returns a DataFrame with `SCORE_COLUMNS` (+ `misbehaviour` when the recording has it): `loss` is the raw
    error (NaN where unscored or skipped), `score` the causal moving average over `filter_k` frames (default:
    the monitor's), `alarm` 1 where the score raises an alarm at theta(epsilon) (`selforacle.alarms`).
    """
    rec = read_recording(directory)
    misbehaviour = rec.log.get("misbehaviour")
    streams = restart_segments(misbehaviour, len(rec))  # each restart begins a new stream, as online
    if monitor.scores_recordings:  # the forecaster scores the frames and the telemetry of the whole recording
        loss, report = monitor.score_recording(directory), LoadReport(loaded=len(rec))
    else:
        frames, kept, report = load_frames(rec, transform=monitor.preprocess, skip_bad=skip_bad)
        loss = np.full(len(rec), np.nan)
        loss[kept] = monitor.score(frames, streams[kept])
    k = int(filter_k or monitor.filter_k_)
    score = filtered(loss, k, misbehaviour)
    theta = monitor.threshold(epsilon)
    log = rec.log
    frame_numbers = log["frame"].to_numpy() if "frame" in log else np.arange(len(rec))
    out = pd.DataFrame({
        "run": rec.name,
        "frame": frame_numbers,
        "image": log["center"].to_numpy(),
        "loss": loss,
        "score": score,
        "alarm": alarms(score, theta).astype(int),
    })
    if "misbehaviour" in log:
        out["misbehaviour"] = pd.to_numeric(log["misbehaviour"], errors="coerce").fillna(0).astype(int).to_numpy()
    return out, report


def score_recordings(
    monitor: Monitor, dirs: Sequence[str | os.PathLike], **kwargs,
) -> tuple[pd.DataFrame, dict[str, LoadReport]]:
    """`score_recording` for each folder, concatenated; run names must be unique."""
    names = [Path(d).name for d in dirs]
    duplicates = {n for n in names if names.count(n) > 1}
    if duplicates:
        raise DataError(f"recordings must have distinct folder names (the 'run' column); repeated: {sorted(duplicates)}")
    parts, reports = [], {}
    for d in dirs:
        df, reports[str(d)] = score_recording(monitor, d, **kwargs)
        parts.append(df)
    return pd.concat(parts, ignore_index=True), reports
