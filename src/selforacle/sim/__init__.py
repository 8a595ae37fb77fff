"""The embedded driving simulator: three tracks, eight conditions, ACODS, expert driver, recordings, gym env.

Panda3D is imported only when a frame is first rendered; gymnasium only by `register_env` / `env`.
See docs/simulator.md.
"""

from __future__ import annotations

from selforacle.healing import HEALING
from selforacle.sim.agent_specs import ConstantAgent, make_agent
from selforacle.sim.conditions import CONDITIONS, check_condition, environment_at
from selforacle.sim.expert import ExpertDriver
from selforacle.sim.runner import RunSummary, collect, run_simulation
from selforacle.sim.simulator import CAMERAS, FRAME_SHAPE, Simulator
from selforacle.sim.tracks import DIRECTIONS, TRACKS, check_direction, check_track, get_track


def register_env() -> None:
    """Register the gymnasium environment "SelfOracle/Driving-v0" (safe to call twice)."""
    from selforacle.sim.env import register_env as _register

    _register()


__all__ = [
    "CAMERAS", "CONDITIONS", "DIRECTIONS", "FRAME_SHAPE", "HEALING", "TRACKS", "ConstantAgent", "ExpertDriver",
    "RunSummary", "Simulator", "check_condition", "check_direction", "check_track", "collect", "environment_at",
    "get_track", "make_agent", "register_env", "run_simulation",
]
