"""The embedded driving simulator: three tracks, eight conditions, ACODS, expert driver, recordings, gym env.

Importing it loads the simulator's own world (tracks, conditions, the expert, `Simulator`) and nothing above it:
the closed-loop runner and the agents (`run_simulation`, `collect`, `RunSummary`, `make_agent`,
`ConstantAgent`), which import the control step, the oracle and the healing policy, load on first use, as does
`HEALING`. Panda3D is imported only when a frame is first rendered; gymnasium only by `register_env` / `env`.
See docs/simulator.md.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from selforacle.sim.conditions import CONDITIONS, check_condition, environment_at
from selforacle.sim.expert import ExpertDriver
from selforacle.sim.simulator import CAMERAS, FRAME_SHAPE, Simulator
from selforacle.sim.tracks import DIRECTIONS, TRACKS, check_direction, check_track, get_track

if TYPE_CHECKING:
    from selforacle.healing import HEALING
    from selforacle.sim.agent_specs import ConstantAgent, make_agent
    from selforacle.sim.runner import RunSummary, collect, run_simulation

_RUNNER = ("RunSummary", "collect", "run_simulation")
_AGENTS = ("ConstantAgent", "make_agent")


def __getattr__(name: str) -> Any:
    """The closed-loop names, imported on first use so that `import selforacle.sim` stays below the control step."""
    if name in _RUNNER:
        from selforacle.sim import runner

        return getattr(runner, name)
    if name in _AGENTS:
        from selforacle.sim import agent_specs

        return getattr(agent_specs, name)
    if name == "HEALING":
        from selforacle.healing import HEALING

        return HEALING
    raise AttributeError(f"module 'selforacle.sim' has no attribute {name!r}")


def register_env() -> None:
    """Register the gymnasium environment "SelfOracle/Driving-v0" (safe to call twice)."""
    from selforacle.sim.env import register_env as _register

    _register()


__all__ = [
    "CAMERAS", "CONDITIONS", "DIRECTIONS", "FRAME_SHAPE", "HEALING", "TRACKS", "ConstantAgent", "ExpertDriver",
    "RunSummary", "Simulator", "check_condition", "check_direction", "check_track", "collect", "environment_at",
    "get_track", "make_agent", "register_env", "run_simulation",
]
