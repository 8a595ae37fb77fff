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


def _smooth_image(seed: int, height: int, width: int) -> np.ndarray:
    """A photo-like image: smooth gradients plus noise (JPEG's rounding shows on both)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:height, 0:width]
    base = np.stack([xx * 255 / width, yy * 255 / height, (xx + yy) * 127 / (width + height)], axis=2)
    return np.clip(base + rng.normal(0, 25, base.shape), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("subsampling", [0, 1, 2])
@pytest.mark.parametrize("quality", [50, 75, 90])
def test_the_jpeg_decoder_gives_pillows_pixels(tmp_path, subsampling, quality):
    import io

    from PIL import Image

    image = _smooth_image(quality + subsampling, 77, 131)  # odd sizes: partial blocks and chroma rows
    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="JPEG", quality=quality, subsampling=subsampling)
    data = buffer.getvalue()
    with Image.open(io.BytesIO(data)) as img:
        expected = np.asarray(img.convert("RGB"))
    np.testing.assert_array_equal(decode_jpeg(data), expected)
    path = tmp_path / "frame.jpg"
    path.write_bytes(data)
    np.testing.assert_array_equal(decode_jpeg(str(path)), expected)
    np.testing.assert_array_equal(decode_jpeg(path), expected)
    with open(path, "rb") as fh:
        np.testing.assert_array_equal(decode_jpeg(fh), expected)


def test_the_decoder_reads_greyscale_jpeg_and_other_formats(tmp_path):
    import io

    from PIL import Image

    grey = _smooth_image(3, 40, 60)[:, :, 0]
    buffer = io.BytesIO()
    Image.fromarray(grey).save(buffer, format="JPEG", quality=90)
    with Image.open(io.BytesIO(buffer.getvalue())) as img:
        expected = np.asarray(img.convert("RGB"))
    out = decode_jpeg(buffer.getvalue())
    assert out.shape == (40, 60, 3)
    np.testing.assert_array_equal(out, expected)
    png = tmp_path / "frame.png"
    colour = _smooth_image(4, 40, 60)
    Image.fromarray(colour).save(png)
    np.testing.assert_array_equal(decode_jpeg(str(png)), colour)


def test_a_broken_jpeg_is_an_error_not_a_frame():
    from PIL import UnidentifiedImageError

    with pytest.raises((UnidentifiedImageError, OSError)):
        decode_jpeg(b"\xff\xd8not a jpeg at all")
