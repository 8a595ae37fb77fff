"""ACODS, automatic restart and the expert driver, with rendering off (fast)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.sim import TRACKS, ExpertDriver, Simulator, run_simulation
from selforacle.sim.acods import Acods
from selforacle.sim.runner import limit_speed
from selforacle.sim.scenery import BARRIER_OFFSET, get_scenery
from selforacle.sim.tracks import CURB_WIDTH, HALF_WIDTH, get_track
from selforacle.sim.vehicle import VehicleState


@pytest.mark.parametrize("direction", ["normal", "reverse"])
@pytest.mark.parametrize("track", TRACKS)
def test_expert_drives_two_laps_without_misbehaviour(track, direction):
    sim = Simulator(track, direction=direction, render=False)
    expert = ExpertDriver(sim.track, seed=3)  # training-mode noise and edge recoveries on
    tel = sim.telemetry
    worst = 0.0
    while sim.laps_completed < 2:
        tel = sim.advance(*expert(None, tel))
        worst = max(worst, abs(tel["cte"]))
        assert tel["misbehaviour"] == 0, (track, direction, tel["frame"])
        assert sim.frame < 12 * 600
    assert sim.obes == 0 and sim.crashes == 0
    assert worst > 1.0  # the noise really moves the car off the centre line


def test_constant_steering_produces_obes_and_the_run_goes_on():
    sim = Simulator("lake", render=False, restart_pause_s=1.0)
    flags, restarts, detections = [], [], 0
    prev = 0
    for _ in range(12 * 90):
        tel = sim.advance(1.0, 1.0)
        flags.append(tel["misbehaviour"])
        if tel["misbehaviour"] and not prev:
            detections += 1
        if tel["restarted"]:
            restarts.append(tel["frame"])
            assert tel["misbehaviour"] == 1  # the restart frame is the last flagged one
            assert abs(sim.telemetry["cte"]) < 0.3  # back on the centre line
        prev = tel["misbehaviour"]
    assert sim.obes >= 5 and sim.obes + sim.crashes == detections
    assert len(restarts) >= detections - 1
    # a flagged run is pause_frames + 1 frames long: detection .. restart inclusive
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], flags, [0]]))))[::2]
    assert set(runs[:-1].tolist()) == {sim.pause_frames + 1}


def test_run_simulation_counts_episodes_with_a_constant_agent():
    summary = run_simulation("jungle", "nominal", 1, "constant:1.0", None, render=False, max_seconds=40,
                             progress=False)
    assert summary.obes + summary.crashes >= 3
    assert summary.frames == 40 * 12
    assert summary.misbehaviour_frames >= (summary.obes + summary.crashes) * 12


@pytest.mark.parametrize("track", TRACKS)
def test_collision_with_a_prop_is_detected(track):
    scenery = get_scenery(track)
    acods = Acods(get_track(track), scenery)
    props = scenery.props
    solid = props.solid()
    xy = np.stack([props.x, props.y], axis=1)
    gaps = [np.sort(np.linalg.norm(xy[solid] - xy[k], axis=1))[1] for k in solid]
    j = int(solid[int(np.argmax(gaps))])  # the most isolated solid prop
    x, y = props.x[j], props.y[j]
    assert acods.hit_prop(x, y, 0.0) == j
    # the car's nose 0.5 m short of the footprint: no hit; 0.2 m into it: hit
    r = props.radius[j]
    assert acods.hit_prop(x - 2.2 - r - 0.5, y, 0.0) != j
    assert acods.hit_prop(x - 2.2 - r + 0.2, y, 0.0) == j


def test_driving_into_a_prop_is_a_crash_not_an_obe():
    sim = Simulator("lake", render=False)
    props = sim.scenery.props
    j = int(props.of_kind("pole")[0])
    pole = np.array([props.x[j], props.y[j]])
    i = sim.track.project(*pole).index
    side = np.sign(np.dot(pole - sim.track.xy[i], sim.track.normal[i]))
    heading = sim.track.tangent[i] + side * sim.track.normal[i]  # 45 degrees toward the pole
    yaw = math.atan2(heading[1], heading[0])
    start = pole - 6.0 * heading / np.linalg.norm(heading)
    sim.state = VehicleState(float(start[0]), float(start[1]), yaw, 8.0)
    sim._proj = sim.track.project(*start)
    sim._hint = sim._proj.index
    kinds = set()
    for _ in range(20):
        tel = sim.advance(0.0, 0.3)
        if tel["misbehaviour"]:
            kinds.add("crash" if tel["crashed"] else "obe")
            break
    assert kinds == {"crash"} and sim.crashes == 1 and sim.obes == 0


def test_obe_threshold_and_mountain_rail():
    track = get_track("mountain")
    acods = Acods(track, get_scenery("mountain"))
    i = 500
    limit = HALF_WIDTH + CURB_WIDTH
    for offset, kind in ((-(limit - 0.1), "none"), (-(limit + 0.1), "obe"), (BARRIER_OFFSET - 1.2, "none")):
        x, y = track.xy[i] + track.normal[i] * offset
        assert acods.check(x, y, float(track.yaw[i]), offset, 0.0).kind == kind
    # the guard rail is on the left (inside) in the normal direction: a corner touching it is a crash
    offset = BARRIER_OFFSET - 0.95 - 0.05
    x, y = track.xy[i] + track.normal[i] * offset
    assert acods.check(x, y, float(track.yaw[i]), offset, 0.0).kind == "crash"
    rev = Acods(track.directed("reverse"), get_scenery("mountain"))
    assert rev.check(x, y, float(track.yaw[i]), -offset, 0.0).kind == "crash"


@settings(max_examples=12, deadline=None)
@given(st.sampled_from(TRACKS), st.floats(-1.0, 1.0), st.floats(0.3, 1.0), st.integers(0, 3))
def test_flagged_runs_span_detection_to_restart(track, steering, throttle, pause):
    """For any constant command: each misbehaviour episode flags exactly pause_frames + 1 frames, one kind each."""
    sim = Simulator(track, render=False, restart_pause_s=pause / 12.0)
    flags, kinds = [], []
    for _ in range(12 * 30):
        tel = sim.advance(steering, throttle)
        flags.append(tel["misbehaviour"])
        kinds.append((tel["obe"], tel["crashed"]))
        assert tel["misbehaviour"] == tel["obe"] + tel["crashed"]
    edges = np.flatnonzero(np.diff(np.concatenate([[0], flags, [0]])))
    starts, ends = edges[::2], edges[1::2]
    assert len(starts) == sim.obes + sim.crashes
    for a, b in zip(starts[:-1], ends[:-1], strict=True):
        assert b - a == sim.pause_frames + 1
        assert len(set(kinds[a:b])) == 1


@settings(max_examples=100, deadline=None)
@given(st.floats(-1, 1), st.floats(0, 40), st.floats(1, 30))
def test_speed_limit_never_accelerates_above_the_limit(throttle, speed, limit):
    out, brake = limit_speed(throttle, speed, limit)
    assert 0.0 <= out <= 1.0 and 0.0 <= brake <= 1.0
    if speed > limit:
        assert out == 0.0
    if throttle < 0:
        assert brake >= min(-throttle, 1.0) - 1e-12
