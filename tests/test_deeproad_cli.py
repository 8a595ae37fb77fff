"""`selforacle monitor train/info/score --kind deeproad`: refusal without weights, stand-in label in the output."""

import json

import numpy as np
import pandas as pd
from click.testing import CliRunner

from selforacle.cli import main
from selforacle.sim.synthetic import write_recording


def test_cli_refuses_then_trains_labelled_standin(tmp_path, nominal_frames):
    rec = tmp_path / "tiny-run"
    write_recording(rec, nominal_frames[:12], misbehaviour=np.zeros(12, dtype=int))
    out = tmp_path / "deeproad.pt"
    runner = CliRunner()
    base = ["monitor", "train", "--kind", "deeproad", "--data", str(rec), "--out", str(out)]
    refused = runner.invoke(main, base)
    assert refused.exit_code == 2
    assert "--vgg-weights" in refused.output and "random-vgg19" in refused.output and not out.exists()

    trained = runner.invoke(main, [*base, "--deeproad-standin", "random-vgg19", "--batch-size", "4"])
    assert trained.exit_code == 0, trained.output
    info = runner.invoke(main, ["monitor", "info", str(out)])
    assert info.exit_code == 0 and "kind: deeproad [DeepRoad STAND-IN: random VGG19" in info.output
    details = json.loads(runner.invoke(main, ["monitor", "info", str(out), "--json"]).output)
    assert details["display_name"].startswith("DeepRoad stand-in") and details["standin"] is True

    scores = tmp_path / "scores.csv"
    result = runner.invoke(main, ["monitor", "score", "--monitor", str(out), "--data", str(rec), "--out", str(scores)])
    assert result.exit_code == 0, result.output
    table = pd.read_csv(scores)
    assert len(table) == 12 and np.isfinite(table["loss"]).all()
