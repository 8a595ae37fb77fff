"""A closed-loop run takes its frames from the open-loop recording of the same run until the healing policy first
acts, and drives exactly as it does rendering every frame: the same log, the same frames seen."""

from __future__ import annotations

import hashlib

import numpy as np
import pandas as pd

from selforacle.data.recordings import read_log
from selforacle.sim.replay import RecordedFrames
from selforacle.sim.runner import run_simulation
from selforacle.study.healing_bound import ForesightOracle

KWARGS = {"max_seconds": 9.0, "progress": False, "seed": 3}
ALARM_FROM = 70


class Seeing(ForesightOracle):
    """The schedule's alarms, keeping a digest of every frame it is shown."""

    def __init__(self, frames: int) -> None:
        super().__init__(np.arange(frames) >= ALARM_FROM, 24)
        self.seen: list[str] = []

    def step(self, frame):
        self.seen.append(hashlib.sha1(np.ascontiguousarray(frame).tobytes()).hexdigest())
        return super().step(frame)


def _closed_loop(tmp_path, name, **extra):
    oracle = Seeing(200)
    summary = run_simulation("lake", "fog", 1, "expert", tmp_path / name, oracle=oracle, healing="handover",
                             fallback="constant:0.0", takeover_s=0.5, images=False, **KWARGS, **extra)
    return summary, oracle.seen, read_log(tmp_path / name)


def test_replayed_frames_drive_the_run_as_rendered_ones(tmp_path):
    run_simulation("lake", "fog", 1, "expert", tmp_path / "open", **KWARGS)
    rendered, seen_rendered, log_rendered = _closed_loop(tmp_path, "rendered")
    replayed, seen_replayed, log_replayed = _closed_loop(tmp_path, "replayed", replay_from=tmp_path / "open")
    assert seen_replayed == seen_rendered and len(seen_rendered) > ALARM_FROM + 20
    columns = [c for c in log_rendered.columns if not c.endswith("_path") and c not in ("center", "left", "right")]
    pd.testing.assert_frame_equal(log_replayed[columns], log_rendered[columns])
    assert log_rendered["fallback"].sum() > 0  # the handover changed the run after the first alarm
    assert rendered.extra["replayed_frames"] == 0
    assert 0 < replayed.extra["replayed_frames"] <= ALARM_FROM


def test_a_recording_of_another_run_serves_no_frame(tmp_path):
    run_simulation("lake", "rain", 1, "expert", tmp_path / "other", max_seconds=3.0, progress=False, seed=9)
    frames = RecordedFrames(tmp_path / "other")
    log = read_log(tmp_path / "other")
    telemetry = {"speed": float(log["speed"].iloc[1]) + 1.0, "cte": 0.0, "time_s": 0.0}
    assert frames.frames(1, telemetry) is None and frames.frames(2, telemetry) is None and frames.served == 0
