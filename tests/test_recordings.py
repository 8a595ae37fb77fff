import numpy as np
import pytest

from selforacle.data.preprocessing import Preprocessing
from selforacle.data.recordings import (
    RecordingWriter,
    concatenate_recordings,
    load_frames,
    load_frames_shared,
    read_log,
    read_recording,
)
from selforacle.errors import DataError
from selforacle.sim.synthetic import road_frames


def make_raw_recording(root, n=5, *, header=False, windows=True, corrupt=None, missing=None):
    """A recording as the Udacity simulator writes it: absolute paths, spaces, E-notation, no side images."""
    img = root / "IMG"
    img.mkdir(parents=True)
    frames = road_frames(n, seed=2)
    lines = ["center,left,right,steering,throttle,brake,speed"] if header else []
    from PIL import Image

    for i in range(n):
        name = f"center_2019_05_31_15_25_{i:02d}_593.jpg"
        if i == corrupt:
            (img / name).write_bytes(b"not a jpeg")
        elif i != missing:
            Image.fromarray(frames[i]).save(img / name)
        prefix = "C:\\Sim\\Data\\IMG\\" if windows else "/data/udacity/IMG/"
        left = f"{prefix}left_2019_05_31_15_25_{i:02d}_593.jpg"
        right = f"{prefix}right_2019_05_31_15_25_{i:02d}_593.jpg"
        lines.append(f"{prefix}{name}, {left}, {right}, {i * 0.01}, 0, 0, 7.890798E-05")
    (root / "driving_log.csv").write_text("\n".join(lines) + "\n")
    return frames


@pytest.mark.parametrize("header", [False, True])
@pytest.mark.parametrize("windows", [False, True])
def test_reads_raw_udacity_format(tmp_path, header, windows):
    make_raw_recording(tmp_path, header=header, windows=windows)
    rec = read_recording(tmp_path)
    assert len(rec) == 5
    assert rec.log["speed"].iloc[0] == pytest.approx(7.890798e-05)
    assert rec.log["steering"].iloc[3] == pytest.approx(0.03)
    assert all(p is not None for p in rec.paths("center"))
    assert all(p is None for p in rec.paths("left"))  # side images missing: tolerated
    frames, kept, report = load_frames(rec, transform=Preprocessing())
    assert frames.shape == (5, 80, 160, 3) and frames.dtype == np.uint8
    assert list(kept) == [0, 1, 2, 3, 4] and report.loaded == 5


def test_relative_paths(tmp_path):
    w = RecordingWriter(tmp_path / "r")
    for f in road_frames(3):
        w.write(f, steering=0.1, throttle=0.2, brake=0.0, speed=10.0)
    w.close()
    rec = read_recording(tmp_path / "r")
    assert rec.log["center"].iloc[0] == "IMG/center_000000.jpg"
    frames, _, _ = load_frames(rec)
    assert frames.shape == (3, 160, 320, 3)


@pytest.mark.parametrize("kind", ["corrupt", "missing"])
def test_bad_centre_image_names_file_and_row(tmp_path, kind):
    make_raw_recording(tmp_path, **{kind: 2})
    rec = read_recording(tmp_path)
    with pytest.raises(DataError, match=r"row 3.*center") as info:
        load_frames(rec)
    assert "center_2019_05_31_15_25_02_593.jpg" in str(info.value)
    frames, kept, report = load_frames(rec, skip_bad=True)
    assert len(frames) == 4 and 2 not in kept
    assert len(report.skipped) == 1 and report.skipped[0][0] == 3
    assert "skipped" in report.summary()


def test_malformed_logs(tmp_path):
    with pytest.raises(DataError, match="not found"):
        read_log(tmp_path / "nope")
    tmp_path.joinpath("driving_log.csv").write_text("")
    with pytest.raises(DataError, match="empty"):
        read_log(tmp_path)
    tmp_path.joinpath("driving_log.csv").write_text("a.jpg, b.jpg, c.jpg, zero, 0, 0, 1\n")
    with pytest.raises(DataError, match="steering"):
        read_log(tmp_path)
    tmp_path.joinpath("driving_log.csv").write_text("a.jpg, b.jpg, c.jpg, nan, 0, 0, 1\n")
    with pytest.raises(DataError, match="finite"):
        read_log(tmp_path)


def test_writer_rows_survive_an_interrupted_run(tmp_path):
    w = RecordingWriter(tmp_path, ("frame", "misbehaviour"))
    for i, f in enumerate(road_frames(4)):
        w.write(f, steering=0.0, throttle=0.0, brake=0.0, speed=0.0, frame=i, misbehaviour=int(i == 2))
    # not closed: a reader still sees every row written so far
    log = read_log(tmp_path)
    assert list(log["frame"]) == [0, 1, 2, 3]
    assert list(log["misbehaviour"]) == [0, 0, 1, 0]
    with pytest.raises(KeyError):
        w.write(road_frames(1)[0], bogus=1)
    w.close()


def test_shared_decode_prepares_each_consumer_like_load_frames(tmp_path):
    make_raw_recording(tmp_path, n=9)
    rec = read_recording(tmp_path)
    small, large = Preprocessing(10, 5, 20, 40), Preprocessing(0, 0, 30, 30)
    every_third = np.arange(9) % 3 == 0
    out = load_frames_shared(rec, {"small": (small, None), "large": (large, every_third)})
    expected_small, _, _ = load_frames(rec, transform=small)
    expected_large, _, _ = load_frames(rec, transform=large, rows=[0, 3, 6])
    np.testing.assert_array_equal(out["small"][0], expected_small)
    np.testing.assert_array_equal(out["small"][1], np.arange(9))
    np.testing.assert_array_equal(out["large"][0], expected_large)
    np.testing.assert_array_equal(out["large"][1], [0, 3, 6])


def test_shared_decode_names_a_corrupt_row(tmp_path):
    make_raw_recording(tmp_path, n=4, corrupt=2)
    with pytest.raises(DataError, match="row 3"):
        load_frames_shared(read_recording(tmp_path), {"all": (Preprocessing(0, 0, 8, 8), None)})


def _rows(writer, frames, side):
    for i, f in enumerate(frames):
        writer.write(f, f[::-1] if side else None, f[:, ::-1] if side else None, steering=0.1 * i, throttle=1.0,
                     brake=0.0, speed=float(i), frame=i)


def _write(root, frames, side):
    with RecordingWriter(root, ("frame",)) as w:
        _rows(w, frames, side)


@pytest.mark.parametrize("side", [True, False])
def test_concatenated_parts_equal_one_writer(tmp_path, side):
    frames = road_frames(5, seed=2)
    with RecordingWriter(tmp_path / "one2", ("frame",)) as w:  # one writer, two parts written in order
        _rows(w, frames[:3], side)
        _rows(w, frames[3:], side)
    _write(tmp_path / "a", frames[:3], side)
    _write(tmp_path / "b", frames[3:], side)
    assert concatenate_recordings([tmp_path / "a", tmp_path / "b"], tmp_path / "joined") == 5
    expected, joined = tmp_path / "one2", tmp_path / "joined"
    assert (joined / "driving_log.csv").read_bytes() == (expected / "driving_log.csv").read_bytes()
    names = sorted(p.name for p in (expected / "IMG").iterdir())
    assert names == sorted(p.name for p in (joined / "IMG").iterdir()) and len(names) == (15 if side else 5)
    for name in names:
        assert (joined / "IMG" / name).read_bytes() == (expected / "IMG" / name).read_bytes()
    assert len(list((tmp_path / "b" / "IMG").iterdir())) == len(names) * 2 // 5  # the parts stay whole


def test_concatenation_refuses_mismatched_parts_and_an_existing_folder(tmp_path):
    _write(tmp_path / "a", road_frames(2), False)
    with RecordingWriter(tmp_path / "b", ("frame", "cte")) as w:
        w.write(road_frames(1)[0], steering=0.0, throttle=0.0, brake=0.0, speed=0.0, frame=0, cte=0.0)
    with pytest.raises(DataError, match="columns"):
        concatenate_recordings([tmp_path / "a", tmp_path / "b"], tmp_path / "joined")
    with pytest.raises(DataError, match="exists"):
        concatenate_recordings([tmp_path / "a"], tmp_path / "a")
