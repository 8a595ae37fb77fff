"""The camera delivers what the Udacity simulator sends: a decoded JPEG, whose bytes the recording keeps, so a
frame scored online equals the frame decoded from the recording."""

from __future__ import annotations

import base64

import numpy as np
import pytest

from selforacle.bridge.protocol import decode_image as decode_image_field
from selforacle.data.recordings import load_frames, read_recording
from selforacle.jpeg import CameraFrame, decode_jpeg, encode_jpeg, jpeg_bytes
from selforacle.sim import Simulator, run_simulation


def test_a_camera_frame_keeps_its_bytes_and_its_views_do_not():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (160, 320, 3), dtype=np.uint8)
    frame = CameraFrame.of(image)
    assert np.array_equal(frame, decode_jpeg(frame.jpeg))
    assert jpeg_bytes(frame) is frame.jpeg
    assert frame[10:].jpeg is None and (frame + 0).jpeg is None and frame.copy().jpeg is None
    assert jpeg_bytes(image) == encode_jpeg(image)


def test_the_bridge_decodes_like_a_recording():
    image = np.random.default_rng(1).integers(0, 256, (160, 320, 3), dtype=np.uint8)
    data = encode_jpeg(image)
    np.testing.assert_array_equal(decode_image_field(base64.b64encode(data).decode()), decode_jpeg(data))


def test_online_frames_equal_the_recorded_ones(tmp_path):
    pytest.importorskip("panda3d")
    seen = []

    def agent(frame, telemetry):
        seen.append(np.array(frame))
        return 0.0, 0.5

    run_simulation("road:2", "rain", 1, agent, tmp_path / "rec", max_seconds=2.0, progress=False,
                   cameras=("center", "left"))
    rec = read_recording(tmp_path / "rec")
    recorded, _, _ = load_frames(rec)
    assert len(seen) == len(recorded) > 10
    np.testing.assert_array_equal(np.stack(seen), recorded)
    left, _, _ = load_frames(rec, camera="left")
    sim = Simulator("road:2", "rain", cameras=("center", "left"))
    first = sim.observe()
    sim.close()
    np.testing.assert_array_equal(first["left"], left[0])
    raw = Simulator("road:2", "rain", jpeg_quality=None)
    pixels = raw.observe()["center"]
    raw.close()
    assert not isinstance(pixels, CameraFrame) and not np.array_equal(pixels, recorded[0])  # JPEG changes pixels
