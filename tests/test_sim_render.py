"""Rendered frames (Panda3D headless), recordings, the live oracle hookup and the gymnasium env."""

from __future__ import annotations

import numpy as np
import pytest

from selforacle.data.recordings import (
    MONITOR_COLUMNS,
    SIM_COLUMNS,
    UDACITY_COLUMNS,
    load_frames,
    read_recording,
)
from selforacle.healing import SLOW_MPH
from selforacle.oracle import OnlineOracle
from selforacle.sim import Simulator, run_simulation

pytest.importorskip("panda3d")


def frames_at(track: str, condition: str, times: list[float], cameras=("center",), seed=0):
    """Centre frames at the given simulated times, the car parked at the start (so only the condition varies)."""
    sim = Simulator(track, condition, seed=seed, cameras=cameras)
    out = []
    try:
        for t in times:
            sim.frame = int(round(t * sim.fps)) - 1
            sim.advance(0.0, 0.0)
            out.append(sim.observe())
    finally:
        sim.close()
    return out


def test_frames_have_the_udacity_shape_and_cameras_differ():
    (frames,) = frames_at("jungle", "nominal", [0.0], cameras=("center", "left", "right"))
    assert set(frames) == {"center", "left", "right"}
    for img in frames.values():
        assert img.shape == (160, 320, 3) and img.dtype == np.uint8
    assert np.abs(frames["left"].astype(int) - frames["right"].astype(int)).mean() > 5
    assert frames["center"].std() > 20  # a real scene, not a blank buffer


@pytest.mark.parametrize("condition", ["nominal", "rain", "daynight+snow"])
def test_same_seed_gives_identical_frames(condition):
    a = frames_at("lake", condition, [0.0, 20.0], seed=7)
    b = frames_at("lake", condition, [0.0, 20.0], seed=7)
    for fa, fb in zip(a, b, strict=True):
        assert np.array_equal(fa["center"], fb["center"])


def test_a_closed_simulator_leaves_no_unused_render_states():
    import panda3d.core as p3d

    frames_at("lake", "fog", [0.0, 5.0, 10.0, 20.0])  # the fog's intensity, so the shader inputs, differ by frame
    assert p3d.RenderState.get_num_unused_states() == 0  # what a worker would otherwise keep run after run
    assert p3d.TransformState.get_num_unused_states() == 0


def test_different_seeds_change_only_the_particles():
    a = frames_at("lake", "rain", [20.0], seed=1)[0]["center"]
    b = frames_at("lake", "rain", [20.0], seed=2)[0]["center"]
    assert not np.array_equal(a, b)
    assert abs(a.mean() - b.mean()) < 3


def test_brightness_falls_at_night():
    day, dusk, night = (f["center"].mean() for f in frames_at("lake", "daynight", [0.0, 12.0, 30.0]))
    assert day > dusk > night
    assert night < 0.4 * day


@pytest.mark.parametrize("track", ["lake", "mountain"])
def test_contrast_falls_with_fog_intensity(track):
    """Edge contrast (mean absolute luminance gradient) and the luminance spread both fall as fog thickens."""
    grey = [f["center"].astype(float).mean(axis=2) for f in frames_at(track, "fog", [0.0, 10.0, 20.0, 30.0])]
    edges = [np.abs(np.diff(g, axis=1)).mean() + np.abs(np.diff(g, axis=0)).mean() for g in grey]
    assert edges[0] > edges[1] > edges[2] > edges[3]
    assert edges[3] < 0.4 * edges[0]
    assert grey[3].std() < grey[1].std()


def test_rain_and_snow_are_visible():
    rain = frames_at("lake", "rain", [0.0, 30.0])
    snow = frames_at("lake", "snow", [0.0, 30.0])
    for low, high in (rain, snow):
        diff = np.abs(high["center"].astype(int) - low["center"].astype(int)).mean()
        assert diff > 10


def test_a_rendered_run_writes_a_recording_the_reader_loads(tmp_path):
    out = tmp_path / "run"
    summary = run_simulation("mountain", "daynight+rain", 1, "expert", out, max_seconds=3, progress=False,
                             cameras=("center", "left", "right"))
    assert summary.frames == 36
    rec = read_recording(out)
    assert list(rec.log.columns[:7]) == list(UDACITY_COLUMNS)
    assert all(c in rec.log.columns for c in SIM_COLUMNS)
    assert len(rec) == 36 and set(rec.log["track"]) == {"mountain"}
    frames, rows, report = load_frames(rec, camera="right")
    assert frames.shape == (36, 160, 320, 3) and report.loaded == 36
    assert rec.log["time_s"].is_monotonic_increasing and rec.log["speed"].iloc[-1] > 5


class FakeStream:
    def push(self, frame: np.ndarray) -> float:
        return float(frame.mean()) / 255.0


class FakeMonitor:
    """Loss = mean brightness; the threshold is fixed so that bright frames alarm."""

    filter_k_ = 2
    reads_telemetry = False

    def __init__(self, theta: float) -> None:
        self.theta = theta

    def threshold(self, epsilon: float) -> float:
        return self.theta if epsilon < 0.1 else self.theta * 0.9

    def stream(self) -> FakeStream:
        return FakeStream()


@pytest.mark.parametrize("healing", ["none", "slow"])
def test_live_oracle_columns_are_recorded(tmp_path, healing):
    # theta 0: always in alarm (episode boundaries under healing: tests/test_alarms_healing.py, theta > 0)
    oracle = OnlineOracle(FakeMonitor(theta=0.0), epsilon=0.05)
    out = tmp_path / healing
    summary = run_simulation("lake", "nominal", 1, "expert", out, oracle=oracle, healing=healing, max_seconds=8,
                             progress=False)
    log = read_recording(out).log
    assert all(c in log.columns for c in MONITOR_COLUMNS)
    assert (log["alarm"] == 1).all() and summary.alarms == len(log)
    assert (log["healing"] == 1).all() and summary.extra["healing_frames"] == len(log)
    assert np.isfinite(log["loss"]).all()
    top = log["speed"].max()
    if healing == "slow":
        assert top <= SLOW_MPH + 1.0
    else:
        assert top > 15.0


@pytest.mark.parametrize("track", ["lake", "road:4"])
def test_gymnasium_env_passes_the_checker(track):
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    from selforacle.sim import register_env
    from selforacle.sim.env import ENV_ID

    register_env()
    register_env()  # safe twice
    env = gym.make(ENV_ID, track=track, max_episode_steps=50)
    try:
        check_env(env.unwrapped, skip_render_check=True)
        obs, info = env.reset(seed=3)
        assert obs.shape == (160, 320, 3) and {"cte", "misbehaviour", "speed", "intensity"} <= set(info)
        obs, reward, terminated, truncated, info = env.step(np.array([0.0, 1.0], np.float32))
        assert not terminated and isinstance(reward, float)
        assert env.unwrapped.sim.track_name == track
    finally:
        env.close()


def test_identical_frames_across_processes():
    """A fresh interpreter renders the same bytes (the scene is rebuilt from fixed seeds, not cached state)."""
    import hashlib
    import subprocess
    import sys

    code = ("import hashlib; from selforacle.sim import Simulator; s = Simulator('jungle', 'daynight+snow', seed=5);"
            "s.frame = 250; s.advance(0.2, 1.0); print(hashlib.sha256(s.observe()['center'].tobytes()).hexdigest())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    sim = Simulator("jungle", "daynight+snow", seed=5)
    sim.frame = 250
    sim.advance(0.2, 1.0)
    mine = hashlib.sha256(sim.observe()["center"].tobytes()).hexdigest()
    sim.close()
    assert out.stdout.strip().splitlines()[-1] == mine


def _road_frame_digest(track: str) -> str:
    import hashlib

    (frames,) = frames_at(track, "rain", [3.0], cameras=("center", "left"), seed=3)
    return hashlib.sha256(b"".join(frames[c].tobytes() for c in ("center", "left"))).hexdigest()


def test_a_road_renders_the_same_frames_in_every_process():
    import subprocess
    import sys

    code = ("import sys; sys.path.insert(0, 'tests'); from test_sim_render import _road_frame_digest; "
            "print(_road_frame_digest('road:5'))")
    other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                           cwd=str(__import__("pathlib").Path(__file__).parents[1]))
    here = _road_frame_digest("road:5")
    assert other.stdout.strip().splitlines()[-1] == here
    assert _road_frame_digest("road:6") != here


_RENDER_HASH = """
import hashlib, sys
from selforacle.sim import Simulator
sim = Simulator("jungle", "daynight+rain", jpeg_quality=None, cameras=("center", "left"))
h = hashlib.sha256()
for i in range(6):
    sim.advance(0.1, 0.6)
    for image in sim.observe().values():
        h.update(image.tobytes())
print(hashlib.sha256(h.digest()).hexdigest())
"""


def test_the_rasteriser_threads_do_not_change_the_pixels():
    import os
    import subprocess
    import sys

    digests = set()
    for threads in ("0", "2"):
        env = {**os.environ, "LP_NUM_THREADS": threads}
        out = subprocess.run([sys.executable, "-c", _RENDER_HASH], env=env, capture_output=True, text=True,
                             check=True, timeout=120)
        digests.add(out.stdout.strip())
    assert len(digests) == 1 and len(next(iter(digests))) == 64
