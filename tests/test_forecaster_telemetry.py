"""The forecaster's online telemetry row equals the row read back from the recording of the same drive: values
are taken as the recording stores them (six significant digits, throttle >= 0), so a tree's split cannot fall
between the online value and the recorded one."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.data.recordings import RecordingWriter, as_recorded, read_recording
from selforacle.monitors.forecaster import TelemetryState, telemetry_rows
from selforacle.sim.synthetic import road_frames

FRAME = road_frames(1, seed=0)[0]
value = st.floats(-1.0, 1.0, allow_nan=False, allow_subnormal=False)
speed = st.floats(0.0, 35.0, allow_nan=False, allow_subnormal=False)


def test_as_recorded_is_what_a_recording_reads_back(tmp_path):
    with RecordingWriter(tmp_path / "rec", ("frame",)) as writer:
        writer.write(FRAME, steering=0.123456789, throttle=0.5, brake=0.0, speed=24.58181818, frame=0)
    log = read_recording(tmp_path / "rec").log
    assert float(log["speed"].iloc[0]) == as_recorded(24.58181818) != 24.58181818
    assert float(log["steering"].iloc[0]) == as_recorded(0.123456789)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(value, value, speed), min_size=2, max_size=6))
def test_online_rows_equal_the_recorded_rows(tmp_path_factory, drive):
    folder = tmp_path_factory.mktemp("rec") / "run"
    state, online = TelemetryState(), []
    last = {"steering": 0.0, "throttle": 0.0, "brake": 0.0}
    with RecordingWriter(folder, ("frame",)) as writer:
        for i, (steering, throttle, spd) in enumerate(drive):
            online.append(state.push({"speed": spd, **last}))  # the command of the frame before, as the controller
            writer.write(FRAME, steering=steering, throttle=max(throttle, 0.0), brake=0.0, speed=spd, frame=i)
            last = {"steering": steering, "throttle": throttle, "brake": 0.0}
    offline = telemetry_rows(read_recording(folder).log)
    np.testing.assert_array_equal(np.array(online), offline)
