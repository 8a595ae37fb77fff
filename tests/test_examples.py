"""The user-extension examples run as a user would run them: a subprocess each, asserting on what they write."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def run_example(name: str, out: Path) -> str:
    res = subprocess.run([sys.executable, str(ROOT / "examples" / name), str(out)], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    return res.stdout


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.slow
def test_own_model_drives_the_simulator_with_a_torch_module_and_a_callable(tmp_path):
    stdout = run_example("own_model.py", tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary) == {"model", "callable"}
    assert summary["model"]["extra"]["agent"] == "Agent('module:TinyNet', speed_limit=30.0)"  # wrapped, not called raw
    assert summary["callable"]["extra"]["agent"] == "Cruise()"
    for name, s in summary.items():
        assert s["frames"] == 48 and s["sim_seconds"] == pytest.approx(4.0)  # 4 simulated seconds at 12 fps
        assert s["extra"]["distance_m"] > 1.0  # the car moved on the user's commands
        log = rows(tmp_path / name / "driving_log.csv")
        assert len(log) == 48 and all((tmp_path / name / r["center"]).is_file() for r in log[:3])
    assert "called 48 times" in stdout


@pytest.mark.slow
def test_own_monitor_registered_under_a_new_id_fits_saves_loads_and_scores(tmp_path):
    stdout = run_example("own_monitor.py", tmp_path)
    assert "ColourShift (colour-shift)" in stdout
    assert (tmp_path / "colour-shift.pt").is_file()
    scores = rows(tmp_path / "SCORES.csv")
    assert list(scores[0]) == ["run", "frame", "image", "loss", "score", "alarm"]
    alarms = {run: sum(int(r["alarm"]) for r in scores if r["run"] == run) for run in ("nominal-test", "dark")}
    assert sum(r["run"] == "dark" for r in scores) == 40
    assert alarms["dark"] >= 36 and alarms["nominal-test"] <= 4  # the user's monitor tells dusk from nominal
    assert f"dark: {alarms['dark']}/40 alarms" in stdout
