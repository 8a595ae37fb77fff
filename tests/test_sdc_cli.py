"""`selforacle sdc train|info|grid`: arguments, outputs and one-line errors with exit status 2."""

from __future__ import annotations

import json

import numpy as np
import torch
from click.testing import CliRunner

from selforacle.cli import main
from selforacle.data.recordings import RecordingWriter


def stripe_frame(steering: float) -> np.ndarray:
    img = np.full((160, 320, 3), 60, dtype=np.uint8)
    centre = int(160 + 110 * steering)
    img[60:135, max(0, centre - 12): centre + 12] = 230
    return img


def _recording(root, n: int = 40, offset: float = 0.0):
    with RecordingWriter(root, ("frame",)) as writer:
        for i in range(n):
            s = 0.5 * ((i % 20) / 10 - 1) + offset
            writer.write(stripe_frame(s), steering=s, throttle=0.5, brake=0.0, speed=20.0, frame=i)
    return root


def test_train_takes_several_recordings_after_one_data_option(tmp_path) -> None:
    a, b = _recording(tmp_path / "a"), _recording(tmp_path / "b", offset=0.1)
    out = tmp_path / "m.pt"
    result = CliRunner().invoke(main, ["sdc", "train", "--model", "dave2", "--data", str(a), str(b), "--out", str(out),
                                       "--epochs", "1", "--seed", "2", "--threads", "1"])
    assert result.exit_code == 0, result.output
    payload = torch.load(out, weights_only=True)
    assert payload["training"]["recordings"] == ["a", "b"] and payload["training"]["frames"] == 80
    assert payload["training"]["config"]["seed"] == 2
    info = CliRunner().invoke(main, ["sdc", "info", str(out)])
    assert info.exit_code == 0 and json.loads(info.output)["model"] == "dave2"


def test_bad_input_is_one_line_and_exit_2(tmp_path) -> None:
    runner = CliRunner()
    missing = runner.invoke(main, ["sdc", "train", "--model", "dave2", "--data", str(tmp_path / "nope"),
                                   "--out", str(tmp_path / "m.pt")])
    assert missing.exit_code == 2 and "recording folder not found" in missing.output
    bad_model = runner.invoke(main, ["sdc", "train", "--model", "dave3", "--data", str(tmp_path), "--out", "x.pt"])
    assert bad_model.exit_code == 2
    bad_track = runner.invoke(main, ["sdc", "grid", "--out", str(tmp_path / "g"), "--tracks", "lakes"])
    assert bad_track.exit_code == 2 and "did you mean 'lake'" in bad_track.output
    bad_file = runner.invoke(main, ["sdc", "info", str(tmp_path / "none.pt")])
    assert bad_file.exit_code == 2 and bad_file.output.count("\n") == 1
