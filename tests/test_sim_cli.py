"""`selforacle sim collect | run | preview`: exit codes, messages and outputs."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner
from PIL import Image

from selforacle.cli import main
from selforacle.data.recordings import read_recording


def invoke(*args: str):
    return CliRunner().invoke(main, ["sim", *args], catch_exceptions=False)


@pytest.mark.parametrize("args, listed", [
    (["run", "--track", "desert", "--agent", "expert", "--out", "x"], "lake, jungle, mountain"),
    (["run", "--track", "lake", "--condition", "haze", "--agent", "expert", "--out", "x"], "daynight+fog"),
    (["preview", "--track", "lake", "--condition", "smog", "--out", "x.png"], "nominal, daynight"),
    (["collect", "--track", "Jungle", "--laps", "1", "--out", "x"], "did you mean 'jungle'"),
])
def test_unknown_names_exit_2_and_list_the_valid_ones(tmp_path, monkeypatch, args, listed):
    monkeypatch.chdir(tmp_path)
    result = invoke(*args)
    assert result.exit_code == 2
    assert listed in result.output
    assert not (tmp_path / "x").exists()


def test_bad_constant_agent_is_one_line(tmp_path):
    result = invoke("run", "--track", "lake", "--agent", "constant:left", "--out", str(tmp_path / "r"),
                    "--max-seconds", "1", "--quiet")
    assert result.exit_code == 2 and "constant:STEERING" in result.output


def test_healing_needs_a_monitor(tmp_path):
    result = invoke("run", "--track", "lake", "--agent", "expert", "--out", str(tmp_path / "r"), "--healing", "slow")
    assert result.exit_code == 2 and "--monitor" in result.output


def test_run_constant_agent_records_obes(tmp_path):
    out = tmp_path / "run"
    result = invoke("run", "--track", "lake", "--agent", "constant:1.0", "--out", str(out), "--max-seconds", "12",
                    "--json", "--quiet")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output.strip().splitlines()[-1])
    assert summary["frames"] == 144 and summary["obes"] >= 1
    log = read_recording(out).log
    assert len(log) == 144 and log["obe"].sum() >= 12 and (log["steering"] == 1.0).all()


def test_collect_both_directions_records_three_cameras(tmp_path, monkeypatch):
    import selforacle.sim.runner as runner

    monkeypatch.setattr(runner, "lap_seconds", lambda track, speed=0: 0.5)  # cap each direction at 1.5 s
    out = tmp_path / "train"
    result = invoke("collect", "--track", "lake", "--laps", "1", "--direction", "both", "--out", str(out), "--quiet")
    assert result.exit_code == 0, result.output
    log = read_recording(out).log
    assert set(log["direction"]) == {"normal", "reverse"}
    assert log["left_path"].notna().all() and log["right_path"].notna().all()
    assert set(log["condition"]) == {"nominal"}


def test_preview_writes_a_small_contact_sheet(tmp_path):
    out = tmp_path / "sheet.png"
    result = invoke("preview", "--track", "lake", "--condition", "daynight", "--out", str(out), "--period", "8")
    assert result.exit_code == 0, result.output
    with Image.open(out) as img:
        assert img.width == 4 * 240 and img.height > 2 * 120
    assert out.stat().st_size < 300_000
