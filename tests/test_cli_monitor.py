import json

import pandas as pd
import pytest
from click.testing import CliRunner

from selforacle.cli import main


@pytest.fixture(scope="module")
def trained(tmp_path_factory, nominal_recording):
    out = tmp_path_factory.mktemp("m") / "sae.pt"
    result = CliRunner().invoke(main, ["monitor", "train", "--kind", "sae", "--data", str(nominal_recording),
                                       "--out", str(out), "--epochs", "2", "--batch-size", "32", "--seed", "1"])
    assert result.exit_code == 0, result.output
    return out


def test_train_info_score(trained, test_recording, tmp_path):
    runner = CliRunner()
    info = runner.invoke(main, ["monitor", "info", str(trained)])
    assert info.exit_code == 0
    for word in ("kind: sae", "format version 2", "calibration split", "KS statistic", "epsilon=0.05", "filter k"):
        assert word in info.output
    info_json = json.loads(runner.invoke(main, ["monitor", "info", str(trained), "--json"]).output)
    assert info_json["kind"] == "sae" and "0.05" in info_json["thresholds"]

    out = tmp_path / "scores.csv"
    result = runner.invoke(main, ["monitor", "score", "--monitor", str(trained), "--data", str(test_recording),
                                  "--out", str(out), "--epsilon", "0.05", "--filter-k", "3"])
    assert result.exit_code == 0, result.output
    table = pd.read_csv(out)
    assert list(table.columns) == ["run", "frame", "image", "loss", "score", "alarm", "misbehaviour"]
    assert len(table) == 40 and (table["run"] == "test-run").all()
    assert list(table["frame"]) == list(range(40))
    assert table["score"].iloc[2] == pytest.approx(table["loss"].iloc[:3].mean())
    assert set(table["alarm"]) <= {0, 1}


def test_threshold_command(tmp_path):
    import numpy as np
    from scipy import stats

    losses = stats.gamma.rvs(5, scale=0.01, size=500, random_state=np.random.default_rng(0))
    csv = tmp_path / "losses.csv"
    pd.DataFrame({"err": losses}).to_csv(csv, index=False)
    out = tmp_path / "t.json"
    result = CliRunner().invoke(main, ["threshold", str(csv), "--epsilon", "0.01", "--column", "err", "--out", str(out)])
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert set(data) == {"shape", "scale", "threshold", "epsilon"}
    assert data["threshold"] == pytest.approx(stats.gamma.ppf(0.99, data["shape"], scale=data["scale"]))


@pytest.mark.parametrize(
    "content, extra",
    [("", []), ("loss\n", []), ("loss\n0.1\nNaN\n0.2\n", []), ("loss\n0.1\nabc\n", []), ("x\n1\n2\n", [])],
)
def test_threshold_bad_input_exits_2_and_writes_nothing(tmp_path, content, extra):
    csv = tmp_path / "losses.csv"
    csv.write_text(content)
    out = tmp_path / "t.json"
    result = CliRunner().invoke(main, ["threshold", str(csv), "--epsilon", "0.05", "--out", str(out), *extra])
    assert result.exit_code == 2
    assert result.output.strip().count("\n") == 0  # one clear line
    assert not out.exists()


def test_bad_train_input_exits_2(tmp_path, nominal_recording):
    runner = CliRunner()
    r = runner.invoke(main, ["monitor", "train", "--kind", "nope", "--data", str(nominal_recording), "--out", "x.pt"])
    assert r.exit_code == 2 and "valid: sae" in r.output
    r = runner.invoke(main, ["monitor", "train", "--kind", "sae", "--data", str(tmp_path / "missing"),
                             "--out", str(tmp_path / "x.pt")])
    assert r.exit_code == 2 and "not found" in r.output
    assert not (tmp_path / "x.pt").exists()
    r = runner.invoke(main, ["monitor", "info", str(tmp_path / "none.pt")])
    assert r.exit_code == 2


def test_train_samples_per_epoch_is_stored(nominal_recording, tmp_path):
    out = tmp_path / "sae.pt"
    result = CliRunner().invoke(main, ["monitor", "train", "--kind", "sae", "--data", str(nominal_recording),
                                       "--out", str(out), "--epochs", "1", "--samples-per-epoch", "16"])
    assert result.exit_code == 0, result.output
    info = json.loads(CliRunner().invoke(main, ["monitor", "info", str(out), "--json"]).output)
    assert info["params"]["samples_per_epoch"] == 16 and info["training"]["samples_per_epoch"] == 16


def test_train_help_shows_each_kinds_own_options():
    """`monitor train --help` ends with every registered kind and the options its class takes."""
    from selforacle.monitors import kinds

    result = CliRunner().invoke(main, ["monitor", "train", "--help"])
    assert result.exit_code == 0
    own = result.output.split("Each kind's own options")[1]
    lines = {line.split()[0]: line for line in own.splitlines() if line.startswith("  ") and line.split()[0] in kinds()}
    assert set(lines) == set(kinds())
    assert "--passes" in lines["mcdropout"] and "--route-map" in lines["forecaster"] and "--passes" not in lines["sae"]


@pytest.mark.parametrize(("kind", "option", "value"), [("sae", "--passes", "4"), ("mcdropout", "--tails", "both"),
                                                       ("forecaster", "--vgg-weights", None), ("lstm", "--learner", "hgb")])
def test_train_refuses_another_kinds_option_in_one_line(kind, option, value, nominal_recording, tmp_path):
    """An option of another kind exits 2 with one line naming it and the kind's own options; nothing is written."""
    from selforacle.commands.monitor import kind_options

    value = value or str(tmp_path / "vgg.pth")
    if value.endswith(".pth"):
        (tmp_path / "vgg.pth").write_bytes(b"x")
    out = tmp_path / "m.pt"
    result = CliRunner().invoke(main, ["monitor", "train", "--kind", kind, "--data", str(nominal_recording),
                                       "--out", str(out), option, value])
    assert result.exit_code == 2 and len(result.output.strip().splitlines()) == 1, result.output
    assert f"{option} does not apply to --kind {kind}" in result.output
    assert f"its own options: {', '.join(kind_options(kind)) or 'none'}" in result.output and not out.exists()
