"""A study worker loads each driving model once and resets it before each run: the runs drive as with a new agent."""

from __future__ import annotations

import pandas as pd
import pytest
from torch import nn

from selforacle.sdc.agent import load_agent, module_agent
from selforacle.study import grid

pytest.importorskip("panda3d")

DRIVING = ["steering", "throttle", "brake", "speed", "cte", "misbehaviour"]


def _drive(agent, out, condition: str = "rain") -> pd.DataFrame:
    grid.drive(agent, "lake", condition, "normal", 1, out, max_seconds=3.0, seed=0)
    return pd.read_csv(out / "driving_log.csv")[DRIVING]


def test_a_worker_agent_drives_each_run_as_a_new_agent_does(tmp_path):
    fresh = _drive(load_agent("chauffeur"), tmp_path / "fresh")  # Chauffeur keeps a window of frames
    first = grid.worker_agent("chauffeur", "torch")
    _drive(first, tmp_path / "other", condition="snow")  # leaves a history behind
    again = grid.worker_agent("chauffeur", "torch")
    assert again is first  # loaded once per worker
    pd.testing.assert_frame_equal(_drive(again, tmp_path / "again"), fresh)
    assert grid.worker_agent("dave2", "torch") is not first


def test_plugin_agents_are_loaded_for_each_run(monkeypatch):
    class Stateful(nn.Module):  # a user's network that may keep state the agent cannot reset
        def forward(self, x):
            return x.mean(dim=(1, 2, 3))

    monkeypatch.setattr(grid, "load_agent", lambda spec, runtime: module_agent(Stateful()))
    assert grid.worker_agent("my.module:factory", "torch") is not grid.worker_agent("my.module:factory", "torch")
