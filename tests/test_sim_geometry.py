"""Tracks, vehicle model and conditions of the embedded simulator (no rendering)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.errors import UnknownIdError
from selforacle.sim import CONDITIONS, TRACKS, environment_at, get_track
from selforacle.sim.conditions import appearance, loop_intensity, parse_condition
from selforacle.sim.scenery import get_scenery
from selforacle.sim.tracks import HALF_WIDTH, lap_seconds
from selforacle.sim.vehicle import MAX_STEER, TOP_SPEED, VehicleState, step_vehicle


def test_names_are_the_papers():
    assert TRACKS == ("lake", "jungle", "mountain")
    assert len(CONDITIONS) == 8 and CONDITIONS[0] == "nominal"
    assert set(CONDITIONS[5:]) == {"daynight+rain", "daynight+snow", "daynight+fog"}


@pytest.mark.parametrize("bad", ["Lake", "desert", ""])
def test_unknown_track_lists_valid_ones(bad):
    with pytest.raises(UnknownIdError) as info:
        get_track(bad)
    assert "lake, jungle, mountain" in str(info.value)


def test_unknown_condition_lists_valid_ones():
    with pytest.raises(UnknownIdError, match="daynight\\+fog"):
        environment_at("haze", 0.0)


@pytest.mark.parametrize("name", TRACKS)
def test_lap_takes_one_to_three_minutes_at_30_mph(name):
    track = get_track(name)
    assert 60.0 <= lap_seconds(track) <= 180.0
    assert np.linalg.norm(track.xy[0] - track.xy[-1]) < 1.0  # closed loop


@pytest.mark.parametrize("name", TRACKS)
def test_reverse_is_the_same_road_the_other_way(name):
    fwd, rev = get_track(name), get_track(name, "reverse")
    assert np.allclose(fwd.xy[0], rev.xy[0])
    assert np.allclose(fwd.xy[1], rev.xy[-1])
    assert fwd.length == pytest.approx(rev.length)
    assert np.dot(fwd.tangent[0], rev.tangent[0]) < -0.99


def test_tracks_differ_in_character():
    radius = {n: 1 / np.abs(get_track(n).curvature).max() for n in TRACKS}
    relief = {n: np.ptp(get_track(n).z) for n in TRACKS}
    assert radius["lake"] > 50 > radius["jungle"] > radius["mountain"]
    assert relief["lake"] < 1.0 < relief["jungle"] and relief["mountain"] > 5.0


@pytest.mark.parametrize("name", TRACKS)
def test_props_stay_off_the_road(name):
    scenery = get_scenery(name)
    props = scenery.props
    assert len(props.solid()) > 10
    dist, _ = get_track(name).distance_to_road(np.stack([props.x, props.y], axis=1))
    assert dist.min() > HALF_WIDTH + 0.5


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(TRACKS), st.integers(0, 10**6), st.floats(-6.0, 6.0))
def test_projection_recovers_lateral_offset(name, i, offset):
    track = get_track(name)
    i %= len(track)
    point = track.xy[i] + track.normal[i] * offset
    proj = track.project(*point, hint=(i + 7) % len(track))
    assert proj.cte == pytest.approx(offset, abs=0.05)
    assert abs((proj.s - track.s[i] + track.length / 2) % track.length - track.length / 2) < 0.3


@settings(max_examples=80, deadline=None)
@given(st.floats(-1, 1), st.floats(-1, 1), st.floats(0, 1), st.floats(0, TOP_SPEED))
def test_vehicle_speed_stays_within_limits(steering, throttle, brake, speed):
    state = VehicleState(0.0, 0.0, 0.3, speed)
    for _ in range(24):
        state = step_vehicle(state, steering, throttle, brake, 1 / 48)
        assert 0.0 <= state.speed <= TOP_SPEED + 1e-9
        assert -1.0 <= state.steering <= 1.0


def test_positive_steering_turns_right_with_the_bicycle_radius():
    state = VehicleState(0.0, 0.0, 0.0, 5.0, 1.0)  # 4.5 m/s^2 at full lock: within the tyres' grip
    after = step_vehicle(state, 1.0, 0.5, 0.0, 0.01)
    assert after.yaw < 0  # clockwise = right
    expected_rate = 5.0 * math.tan(MAX_STEER) / 2.6
    assert -after.yaw / 0.01 == pytest.approx(expected_rate, rel=0.05)


def test_intensity_loops_between_min_and_max():
    assert loop_intensity(0.0, 60.0) == pytest.approx(0.0)
    assert loop_intensity(30.0, 60.0) == pytest.approx(1.0)
    assert loop_intensity(60.0, 60.0) == pytest.approx(0.0, abs=1e-12)
    values = [environment_at("rain", t).rate for t in np.linspace(0, 60, 121)]
    assert min(values) == pytest.approx(100.0) and max(values) == pytest.approx(10000.0)
    assert max(environment_at("snow", t).rate for t in np.linspace(0, 60, 121)) == pytest.approx(800.0)


def test_daynight_cycle_goes_through_night_and_back():
    days = [environment_at("daynight", t).daylight for t in (0.0, 15.0, 30.0, 45.0, 60.0)]
    assert days[0] == pytest.approx(1.0) and days[2] == pytest.approx(0.0)
    assert 0.0 < days[1] < 1.0 and 0.0 < days[3] < 1.0 and days[4] == pytest.approx(1.0)
    assert appearance(environment_at("daynight", 30.0)).headlights == pytest.approx(1.0)
    assert appearance(environment_at("nominal", 30.0)).headlights == 0.0


@pytest.mark.parametrize("name", CONDITIONS)
def test_every_condition_parses_and_nominal_is_constant(name):
    daynight, weather = parse_condition(name)
    assert daynight == ("daynight" in name)
    looks = {appearance(environment_at(name, t)) for t in (0.0, 20.0, 40.0)}
    assert (len(looks) == 1) == (name == "nominal")


@pytest.mark.parametrize("weather", ["rain", "snow", "fog"])
def test_fog_density_grows_with_weather_intensity(weather):
    lo = appearance(environment_at(weather, 0.0)).fog_density
    hi = appearance(environment_at(weather, 30.0)).fog_density
    assert hi > 5 * lo
