"""Stressors: conditions that change the car (ground speed, steering latency) and leave the image nominal."""

from __future__ import annotations

import math

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.cli import main
from selforacle.sim.agent_specs import make_agent
from selforacle.sim.conditions import (
    ALL_CONDITIONS,
    CONDITIONS,
    STRESSOR_MAX,
    STRESSORS,
    appearance,
    check_condition,
    environment_at,
    loop_intensity,
)
from selforacle.sim.simulator import Simulator
from selforacle.sim.vehicle import MAX_LATERAL_ACCEL, MAX_STEER, WHEELBASE, VehicleState, step_vehicle
from selforacle.study.config import StudyConfig


def expert_drive(condition: str, frames: int, *, lo: float = 0.0, hi: float = 1.0, render: bool = False):
    """Telemetry (and centre frames when rendering) of the expert driving `frames` frames of lake."""
    sim = Simulator("lake", condition, render=render, min_intensity=lo, max_intensity=hi)
    expert = make_agent("expert", sim.track, seed=0)
    tel, images, rows = sim.telemetry, [], []
    try:
        for _ in range(frames):
            observed, tel = sim.step(*expert(None, tel)) if render else ({}, sim.advance(*expert(None, tel)))
            rows.append((tel["x"], tel["y"], tel["yaw"], tel["speed"], tel["misbehaviour"]))
            if render:
                images.append(observed["center"])
    finally:
        sim.close()
    return rows, images


def test_stressors_are_conditions_apart_from_the_papers_eight():
    assert STRESSORS == ("speed", "delay") and ALL_CONDITIONS == CONDITIONS + STRESSORS
    assert all(check_condition(s) == s for s in STRESSORS)
    assert set(STRESSOR_MAX) == set(STRESSORS)


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(STRESSORS), st.floats(0.0, 600.0))
def test_stressor_intensity_follows_the_weather_schedule_and_leaves_the_look_nominal(name, t):
    env = environment_at(name, t)
    assert env.intensity == pytest.approx(loop_intensity(t, 60.0))
    assert env.rate == 0.0 and env.weather == "none"
    assert appearance(env) == appearance(environment_at("nominal", t))
    gain = 1.0 + STRESSOR_MAX["speed"] * env.intensity if name == "speed" else 1.0
    assert env.speed_factor == pytest.approx(gain)
    assert env.steering_delay_s == pytest.approx(STRESSOR_MAX["delay"] * env.intensity if name == "delay" else 0.0)


@pytest.mark.parametrize("name", STRESSORS)
def test_at_intensity_zero_a_stressor_run_equals_a_nominal_run_frame_for_frame(name):
    nominal, nominal_frames = expert_drive("nominal", 24, render=True)
    stressed, stressed_frames = expert_drive(name, 24, lo=0.0, hi=0.0, render=True)
    assert stressed == nominal
    assert all(np.array_equal(a, b) for a, b in zip(stressed_frames, nominal_frames, strict=True))
    long_nominal, _ = expert_drive("nominal", 1200)
    assert expert_drive(name, 1200, lo=0.0, hi=0.0)[0] == long_nominal


def test_at_full_speed_intensity_the_car_covers_the_stated_factor_more_ground():
    def ground(condition: str, lo: float, hi: float) -> tuple[float, float]:
        sim = Simulator("lake", condition, render=False, min_intensity=lo, max_intensity=hi)
        x0, y0 = sim.telemetry["x"], sim.telemetry["y"]
        for _ in range(36):  # 3 s straight ahead from rest, the same speedometer readings in both runs
            tel = sim.advance(0.0, 1.0)
        assert not tel["misbehaviour"]
        return math.hypot(tel["x"] - x0, tel["y"] - y0), tel["speed"]

    (base, base_speed), (fast, fast_speed) = ground("nominal", 0, 1), ground("speed", 1, 1)
    assert fast_speed == pytest.approx(base_speed)
    assert fast / base == pytest.approx(1.0 + STRESSOR_MAX["speed"], rel=1e-6)


def test_under_delay_the_wheel_angle_lags_the_command_by_the_stated_time():
    sim = Simulator("lake", "delay", render=False, min_intensity=1.0, max_intensity=1.0)
    delay = STRESSOR_MAX["delay"]
    for _ in range(12):
        sim.advance(0.0, 0.3)
    issued = sim.time_s
    h = sim.dt / sim.substeps
    moved_at = None
    for _ in range(int(delay * sim.fps) + 3):
        before = sim.time_s
        sim.advance(0.4, 0.3)
        if moved_at is None and sim.state.steering > 0:
            # the wheel moved within this frame: find the substep (the first at or after issued + delay)
            moved_at = before + math.ceil((issued + delay - before) / h - 1e-9) * h
    assert moved_at is not None
    assert delay <= moved_at - issued < delay + h + 1e-9
    # at intensity 0 the wheel moves in the very frame the command is issued
    sim = Simulator("lake", "delay", render=False, min_intensity=0.0, max_intensity=0.0)
    sim.advance(0.4, 0.3)
    assert sim.state.steering > 0


def test_a_delayed_wheel_follows_a_sine_command_by_the_delay():
    fps, delay = 12.0, STRESSOR_MAX["delay"]
    sim = Simulator("lake", "delay", render=False, fps=fps, substeps=12, min_intensity=1.0, max_intensity=1.0)
    command, wheel = [], []
    for k in range(240):
        c = 0.05 * math.sin(2 * math.pi * 0.2 * k / fps)
        sim.advance(c, 0.2)
        command.append(c)
        wheel.append(sim.state.steering)
    command, wheel = np.array(command), np.array(wheel)
    lags = range(0, 40)
    errors = [np.abs(wheel[lag:] - command[: len(command) - lag]).mean() for lag in lags]
    best = lags[int(np.argmin(errors))]
    assert abs(best / fps - delay) <= 1.0 / fps + 1e-9


def test_the_tyres_hold_no_more_than_their_grip():
    fast = VehicleState(0.0, 0.0, 0.0, 20.0, 1.0)
    after = step_vehicle(fast, 1.0, 0.5, 0.0, 0.01)
    assert abs(after.yaw) / 0.01 * after.speed == pytest.approx(MAX_LATERAL_ACCEL, rel=0.02)
    slow = VehicleState(0.0, 0.0, 0.0, 4.0, 0.2)
    after = step_vehicle(slow, 0.2, 0.5, 0.0, 0.01)
    assert abs(after.yaw) / 0.01 == pytest.approx(4.0 * math.tan(0.2 * MAX_STEER) / WHEELBASE, rel=0.02)


@pytest.mark.parametrize("name", STRESSORS)
def test_the_frames_of_a_stressor_run_look_nominal(name):
    _, nominal = expert_drive("nominal", 36, render=True)
    _, stressed = expert_drive(name, 36, lo=1.0, hi=1.0, render=True)
    a, b = np.stack(nominal).astype(float), np.stack(stressed).astype(float)
    assert np.abs(a.mean(axis=(0, 1, 2)) - b.mean(axis=(0, 1, 2))).max() < 4.0
    assert np.abs(a.std(axis=(0, 1, 2)) / b.std(axis=(0, 1, 2)) - 1).max() < 0.08


def test_the_study_takes_stressors_beside_the_default_grid(tmp_path):
    config = StudyConfig(out=tmp_path, stressors=("speed", "delay"))
    assert config.conditions_or_all() == (*CONDITIONS, "speed", "delay")
    assert StudyConfig(out=tmp_path).conditions_or_all() == CONDITIONS
    only = StudyConfig(out=tmp_path, conditions=("nominal", "delay"), stressors=("delay",))
    assert only.conditions_or_all() == ("nominal", "delay")


def test_the_cli_refuses_an_unknown_stressor(tmp_path):
    result = CliRunner().invoke(main, ["study", "--out", str(tmp_path / "s"), "--stressors", "fog"])
    assert result.exit_code == 2 and "stressor" in result.output


def test_the_preview_of_a_stressor_plots_it_below_the_frames():
    from selforacle.sim.preview import contact_sheet

    weather = contact_sheet("lake", "fog", shots=2, columns=2, period_s=4.0)
    stressed = contact_sheet("lake", "delay", shots=2, columns=2, period_s=4.0)
    assert stressed.width == weather.width and stressed.height > weather.height + 100
    plot = np.asarray(stressed)[weather.height:]
    assert (plot.min(axis=2) > 240).mean() > 0.5  # a white plot area with a curve on it
    assert (np.abs(plot[..., 0].astype(int) - plot[..., 2].astype(int)) > 80).any()  # the red curve
