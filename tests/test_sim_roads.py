"""The procedural road family `road:SEED`: names and ranges, determinism, validity, and the expert driving it."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.cli import main
from selforacle.errors import TrackNameError
from selforacle.monitors.forecaster import Route
from selforacle.sim import scenery as scenery_module
from selforacle.sim import tracks as tracks_module
from selforacle.sim.expert import ExpertDriver
from selforacle.sim.roads import (
    ROAD_MIN_GAP,
    ROAD_MIN_RADIUS,
    SEED_MAX,
    THEMES,
    build_centre_line,
    road_problems,
    road_spec,
)
from selforacle.sim.scenery import BARRIER_OFFSET, WATER_CLEARANCE, WATER_LEVEL, get_scenery
from selforacle.sim.simulator import Simulator
from selforacle.sim.tracks import HALF_WIDTH, check_track, get_track, parse_tracks, track_spec
from selforacle.study.grid import GridRun

BAD_NAMES = ("road:", "road:-1", "road:abc", "road:5-2", f"road:{SEED_MAX + 1}", "roads:3", "lake2")


def test_names_and_ranges():
    assert check_track("road:007") == "road:7"
    assert check_track("lake") == "lake"
    assert parse_tracks("lake, road:3-5,road:4,mountain") == ("lake", "road:3", "road:4", "road:5", "mountain")
    assert parse_tracks(["road:0-0"]) == ("road:0",)
    assert check_track(f"road:{SEED_MAX}") == f"road:{SEED_MAX}"


@pytest.mark.parametrize("bad", BAD_NAMES)
def test_bad_names_name_the_valid_forms(bad):
    with pytest.raises(TrackNameError) as err:
        parse_tracks(f"lake,{bad}")
    message = str(err.value)
    assert "\n" not in message and "road:SEED" in message and "road:FIRST-LAST" in message and repr(bad) in message


def test_huge_range_is_refused():
    with pytest.raises(TrackNameError, match="at most"):
        parse_tracks("road:0-2147483647")


@pytest.mark.parametrize("bad", BAD_NAMES)
def test_bad_names_exit_2_with_one_line(bad, tmp_path):
    result = CliRunner().invoke(main, ["sim", "preview", "--track", bad, "--out", str(tmp_path / "p.png")])
    assert result.exit_code == 2
    line = [x for x in result.output.splitlines() if "road:SEED" in x]
    assert len(line) == 1 and "road:FIRST-LAST" in line[0]
    study = CliRunner().invoke(main, ["study", "--out", str(tmp_path / "s"), "--tracks", f"lake,{bad}"])
    assert study.exit_code == 2 and "road:SEED" in study.output and "Traceback" not in study.output


def test_same_seed_same_road_and_scenery():
    first = road_spec(41)
    tracks_module._base_track.cache_clear()
    scenery_module._scenery.cache_clear()
    a, b = get_track("road:41"), get_scenery("road:41")
    tracks_module._base_track.cache_clear()
    scenery_module._scenery.cache_clear()
    assert road_spec(41) == first
    c, d = get_track("road:41"), get_scenery("road:41")
    assert a is not c and np.array_equal(a.xy, c.xy) and np.array_equal(a.z, c.z)
    assert np.array_equal(b.props.x, d.props.x) and np.array_equal(b.height, d.height)
    assert road_spec(42) != first


def test_theme_follows_the_seed_and_named_tracks_keep_theirs():
    assert [track_spec(f"road:{s}").theme for s in range(6)] == [*THEMES, *THEMES]
    assert [track_spec(t).theme for t in THEMES] == list(THEMES)
    assert track_spec("lake").look_seed == 1004  # the named tracks' road look as before the family existed


@settings(max_examples=25, deadline=None)
@given(st.integers(0, SEED_MAX))
def test_every_road_is_valid(seed):
    name = f"road:{seed}"
    track = get_track(name)
    assert road_problems(track.xy, track.z) == []
    assert 1 / np.abs(track.curvature).max() >= ROAD_MIN_RADIUS - 1e-6
    scenery = get_scenery(name)
    solid = scenery.props.solid()
    dist, _ = track.distance_to_road(np.column_stack([scenery.props.x, scenery.props.y]))
    assert (dist[solid] - scenery.props.radius[solid] >= HALF_WIDTH).all()  # no scenery on the asphalt
    for rail in scenery.barriers:
        rail_dist, _ = track.distance_to_road(rail[:, :2])
        assert rail_dist.min() >= BARRIER_OFFSET - 0.05
    assert track_spec(name).theme == THEMES[seed % 3]
    if scenery.water_level is not None:  # the lake theme: the road never runs under its water
        assert scenery.water_level <= track.z.min() - WATER_CLEARANCE + 1e-9


def test_a_road_that_dips_low_gets_its_lake_lowered():
    """road:56732205 dips to -1.58 m, below the lake theme's usual water level: its lake lies lower; the lake
    track (road at 0 m) and a road that stays high keep the usual level."""
    low = get_track("road:56732205")
    assert low.z.min() < WATER_LEVEL
    assert get_scenery("road:56732205").water_level == pytest.approx(low.z.min() - WATER_CLEARANCE)
    assert get_scenery("lake").water_level == WATER_LEVEL
    assert get_scenery("road:0").water_level == WATER_LEVEL


def test_validity_rules_catch_bad_shapes():
    tight = build_centre_line(tracks_module.SPECS["mountain"])
    assert any("radius" in p for p in road_problems(*tight))
    theta = np.linspace(0, 2 * np.pi, 4000, endpoint=False)  # a peanut whose waist is narrower than the gap
    r = 120 * (1 + 0.92 * np.cos(2 * theta))
    xy = np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1)
    assert any(f"{ROAD_MIN_GAP:g} m" in p for p in road_problems(xy, np.zeros(len(xy))))


def test_road_in_routes_and_folder_names():
    route = Route.parse("road:7:reverse")
    assert (route.track, route.direction) == ("road:7", "reverse")
    assert Route.parse("road:7").direction == "normal"
    assert GridRun("dave2", "road:7", "rain").name == "dave2-road7-rain"


def test_expert_drives_a_hundred_roads_clean():
    """Headless (no rendering): each road from 120 m before its tightest curve to 200 m after it, both ways."""
    failures = []
    for seed in range(100):
        direction = ("normal", "reverse")[seed % 2]
        track = get_track(f"road:{seed}", direction)
        start = (float(track.s[int(np.abs(track.curvature).argmax())]) - 120.0) % track.length
        sim = Simulator(f"road:{seed}", "nominal", direction, render=False, start_s=start)
        expert = ExpertDriver(sim.track, seed=seed)
        telemetry = sim.telemetry
        while sim.progress < 320.0 and sim.time_s < 120.0:
            telemetry = sim.advance(*expert(None, telemetry))
        if sim.obes or sim.crashes or sim.progress < 320.0:
            failures.append((seed, sim.obes, sim.crashes, round(sim.progress)))
    assert failures == []
