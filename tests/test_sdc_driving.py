"""The shipped default models drive the embedded simulator (rendered) and the grid counts misbehaviours."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from selforacle.sdc.agent import load_agent
from selforacle.sim.tracks import TRACKS
from selforacle.study.grid import count_episodes, markdown_table, plan, run_grid

pytest.importorskip("panda3d")


def _drive(agent, track: str, seconds: float, direction: str = "normal") -> dict:
    from selforacle.sim.simulator import Simulator

    with Simulator(track, "nominal", direction, seed=0) as sim:
        frames, telemetry = sim.reset()
        agent.reset()
        while sim.time_s < seconds:
            steering, throttle = agent(frames["center"], telemetry)
            frames, telemetry = sim.step(steering, throttle)
        return {"obes": sim.obes, "crashes": sim.crashes, "progress": sim.progress, "speed": telemetry["speed"]}


@pytest.mark.slow
@pytest.mark.parametrize("track", TRACKS)
def test_default_dave2_drives_a_stretch_of_each_track_without_leaving_the_road(track: str) -> None:
    result = _drive(load_agent("dave2"), track, seconds=20.0)
    assert result["obes"] == 0 and result["crashes"] == 0, result
    assert result["progress"] > 150.0, result  # it really drove (about 12 m/s after the start)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["epoch", "chauffeur"])
def test_other_default_models_drive_a_stretch_of_the_lake_track(name: str) -> None:
    result = _drive(load_agent(name), "lake", seconds=12.0, direction="reverse")
    assert result["obes"] == 0 and result["crashes"] == 0, result
    assert result["progress"] > 80.0, result


def test_count_episodes_splits_obes_and_crashes() -> None:
    log = pd.DataFrame({"misbehaviour": [0, 1, 1, 0, 0, 1, 0, 1], "crashed": [0, 0, 0, 0, 0, 1, 0, 0]})
    assert count_episodes(log) == (2, 1)
    assert count_episodes(pd.DataFrame({"steering": [0.0]})) == (0, 0)


def test_grid_runs_are_resumable_and_tabulated(tmp_path) -> None:
    calls = []

    class Straight:
        def __call__(self, frame: np.ndarray, telemetry: dict) -> tuple[float, float]:
            calls.append(1)
            return 0.0, 0.5

        def reset(self) -> None:
            pass

    made = []

    def factory(spec: str) -> Straight:
        made.append(spec)
        return Straight()

    runs = plan(["dave2"], ["lake"], ["nominal", "fog"])
    table = run_grid(tmp_path, runs, laps=1, max_seconds=1.0, progress=False, agent_factory=factory)
    assert list(table["condition"]) == ["nominal", "fog"] and (table["frames"] > 5).all()
    assert made == ["dave2", "dave2"]  # each run starts from its own agent, whatever ran before it
    first = len(calls)
    again = run_grid(tmp_path, runs, laps=1, max_seconds=1.0, progress=False, agent_factory=lambda _: Straight())
    assert len(calls) == first and again.equals(table)  # finished runs are skipped
    md = (tmp_path / "grid.md").read_text()
    assert "| dave2 | lake | normal |" in md and "0/0" in md
    assert (tmp_path / "grid.csv").is_file() and (tmp_path / "recordings" / "dave2-lake-fog" / "run.json").is_file()
    assert markdown_table(table.iloc[0:0]) == "No finished runs.\n"
