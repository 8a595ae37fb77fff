"""The forecaster's route source: the odometer places the car by its own speed, the route reads the road's
curvature ahead, online equals offline (across a restart too), and the route comes from the run, never the pose."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.data.recordings import load_frames, read_recording
from selforacle.errors import DataError
from selforacle.monitors.forecaster import (
    ROUTE_AHEAD_M,
    Forecaster,
    Odometer,
    Route,
    base_names,
    load_run,
    route_rows,
    run_route,
)
from selforacle.restarts import restart_segments
from selforacle.sim.tracks import get_track
from selforacle.sim.vehicle import MPH
from test_forecaster import LABELS, scripted, write_run


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0, 60), min_size=1, max_size=50), st.sampled_from([10.0, 12.0, 20.0]))
def test_the_odometer_integrates_the_speed_online_as_in_batch(speeds, fps):
    batch = Odometer(fps).run(np.asarray(speeds))
    online = Odometer(fps)
    np.testing.assert_allclose([online.push(v) for v in speeds], batch, rtol=0, atol=1e-9)
    assert batch[-1] == pytest.approx(sum(speeds) * MPH / fps)


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(["lake", "jungle", "mountain"]), st.sampled_from(["normal", "reverse"]),
       st.floats(0, 5000))
def test_the_route_reads_the_curvature_ahead_around_the_lap(track, direction, s):
    route = Route(track, direction)
    once, lapped = route.curvature_ahead(np.array([s])), route.curvature_ahead(np.array([s + route.length]))
    np.testing.assert_allclose(once, lapped, rtol=0, atol=1e-12)
    assert once.shape == (1, len(ROUTE_AHEAD_M)) and (once >= 0).all()
    kappa = np.abs(get_track(track, direction).curvature)
    assert once.max() <= kappa.max() + 1e-12


def test_a_curve_ahead_shows_before_the_car_reaches_it():
    route = Route("lake")
    road = get_track("lake")
    sharpest = float(road.s[int(np.argmax(np.abs(road.curvature)))])
    rows = route.curvature_ahead(np.array([sharpest - 80.0, sharpest]))
    # 80 m before the sharpest bend the 80 m column sees it; at the bend the 0 m column does
    assert rows[0, -1] > rows[0, 0] and rows[1, 0] > rows[1, -1] * 0.5
    assert rows[0, -1] == pytest.approx(rows[1, 0])


def test_unknown_routes_and_missing_routes_are_refused(tmp_path):
    with pytest.raises(DataError, match="track"):
        Route.parse("moon")
    with pytest.raises(DataError):
        Forecaster(sources=("image", "telemetry", "route"), route="lake:sideways")._check_params()
    (tmp_path / "run.json").write_text(json.dumps({"model": "dave2"}))
    with pytest.raises(DataError, match="route is unknown"):
        run_route(tmp_path)
    assert run_route(tmp_path, "mountain:reverse").direction == "reverse"


@pytest.fixture(scope="module")
def route_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("route")
    out = {}
    for name, seed, fails in (("a", 1, [60, 150, 220]), ("b", 2, [80, 190]), ("test", 4, [70, 170]),
                              ("nominal", 5, [])):
        frames, mis, steer = scripted(seed, fails, [])
        write_run(base / name, frames, mis, steer, "nominal" if name == "nominal" else "rain")
        out[name] = base / name
    return out


@pytest.fixture(scope="module")
def route_forecaster(route_runs):
    model = Forecaster(driving_model="dave2", max_iter=40, negative_stride=1, sources=("image", "telemetry", "route"),
                       **LABELS)
    data = {k: load_run(v, route=run_route(v)) for k, v in route_runs.items()}
    return model.fit_runs([data["a"], data["b"]], [data["nominal"]])


def test_the_route_columns_come_from_the_recorded_speed_not_the_pose(route_runs):
    run = load_run(route_runs["test"], route=Route("lake"))
    assert run.base.shape[1] == len(base_names((), route=True))
    speed = read_recording(route_runs["test"]).log["speed"].to_numpy(dtype=float)
    np.testing.assert_array_equal(run.base[:, -len(ROUTE_AHEAD_M):], route_rows(Route("lake"), speed, 12.0))


def test_online_equals_offline_with_the_route_and_a_restart_keeps_the_place(route_forecaster, route_runs):
    offline = route_forecaster.score_recording(route_runs["test"])
    rec = read_recording(route_runs["test"])
    frames, _, _ = load_frames(rec)
    log = rec.log
    with pytest.raises(DataError, match="set its route"):
        route_forecaster.stream()
    route_forecaster.set_route("lake")
    streams = restart_segments(log["misbehaviour"].to_numpy())
    assert streams[-1] >= 1  # the run restarts
    stream, online = route_forecaster.stream(), []
    for t in range(len(rec)):
        new = t > 0 and streams[t] != streams[t - 1]
        if new:  # a restart opens a new stream: the place on the route carries over, the history starts again
            odometer = stream.odometer.s
            stream = route_forecaster.stream()
            assert stream.odometer.s == odometer
        tel = {"speed": float(log["speed"].iloc[t]),
               **{c: float(log[c].iloc[t - 1]) if t and not new else 0.0 for c in ("steering", "throttle", "brake")}}
        online.append(stream.push(frames[t], tel))
    np.testing.assert_allclose(np.asarray(online, dtype=float), offline, rtol=0, atol=1e-12)  # every frame
    assert route_forecaster.set_route("lake").stream().odometer.s == 0.0  # a new run starts at the route's start


def test_the_threshold_values_of_a_nominal_run_come_from_a_learner_that_never_saw_its_track(route_runs):
    import dataclasses

    data = {k: load_run(v, route=run_route(v)) for k, v in route_runs.items()}
    a, b = dataclasses.replace(data["a"], track="lake"), dataclasses.replace(data["b"], track="jungle")
    nominal = dataclasses.replace(data["nominal"], track="lake")
    params = {"driving_model": "dave2", "max_iter": 40, "negative_stride": 1,
              "sources": ("image", "telemetry", "route"), **LABELS}
    crossed = Forecaster(cross_track_calibration=True, **params).fit_runs([a, b], [nominal])
    plain = Forecaster(**params).fit_runs([a, b], [nominal])
    only_b = Forecaster(cross_track_calibration=False, **params).fit_runs([b], [nominal])
    # the learner itself is the same; only the nominal values behind the threshold differ
    np.testing.assert_array_equal(crossed.score_run(data["test"]), plain.score_run(data["test"]))
    np.testing.assert_array_equal(plain.calibration_errors_, plain.score_run(nominal))
    np.testing.assert_array_equal(crossed.calibration_errors_, only_b.score_run(nominal))
    assert not np.array_equal(crossed.calibration_errors_, plain.calibration_errors_)
    # with one track only there is no other track to learn from: the fitted learner's values
    same = Forecaster(cross_track_calibration=True, **params).fit_runs([a], [nominal])
    np.testing.assert_array_equal(same.calibration_errors_, same.score_run(nominal))


def test_the_study_trains_a_forecaster_again_when_its_file_was_made_with_other_parameters(route_forecaster,
                                                                                         tmp_path):
    import torch

    from selforacle.study.forecasting import is_current

    path = tmp_path / "f.pt"
    route_forecaster.save(path)

    class Store:
        def step_info(self, key):
            return None  # a file stored without its runs: trained on the study's own runs

    class Study:
        store = Store()

        def is_trained(self, name):
            return True

        def monitor_file(self, name):
            return path

    same = Forecaster(**{k: v for k, v in route_forecaster.get_params().items()})
    assert is_current(Study(), "f", same)
    assert not is_current(Study(), "f", Forecaster(**{**same.get_params(), "learner": "hgb"}))
    payload = torch.load(path, weights_only=True)
    del payload["params"]["cross_track_calibration"]  # a file written before the parameter existed
    torch.save(payload, path)
    assert not is_current(Study(), "f", same)
