"""Agent specs for `sim run --agent`: 'expert', 'constant:STEERING', or a driving model (delegated to sdc).

An agent follows `selforacle.control.Agent`: ``agent(frame, telemetry) -> (steering, throttle)``, with an
optional ``reset()`` called after every automatic restart. A `torch.nn.Module` is wrapped with the built-in
models' preprocessing and throttle rule (`selforacle.sdc.agent.module_agent`).
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from typing import Any

import numpy as np

from selforacle.control import Agent
from selforacle.errors import SelfOracleError
from selforacle.sim.expert import ExpertDriver
from selforacle.sim.tracks import Track

__all__ = ["Agent", "ConstantAgent", "is_torch_module", "make_agent"]


class ConstantAgent:
    """Always the same steering; full throttle below the speed limit, none above it."""

    def __init__(self, steering: float, *, speed_limit: float = 30.0) -> None:
        if not -1.0 <= steering <= 1.0:
            raise ValueError(f"constant steering must be in [-1, 1], got {steering}")
        self.steering = float(steering)
        self.speed_limit = speed_limit

    def __call__(self, frame: np.ndarray | None, telemetry: Mapping[str, Any]) -> tuple[float, float]:
        return self.steering, 1.0 if float(telemetry["speed"]) < self.speed_limit else 0.0

    def __repr__(self) -> str:
        return f"ConstantAgent({self.steering})"


def is_torch_module(obj: object) -> bool:
    """True for a `torch.nn.Module` (without importing torch: a module cannot exist before torch is imported)."""
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(obj, torch.nn.Module)


def make_agent(spec: str | Agent, track: Track, *, speed_limit: float = 30.0, seed: int = 0,
               fps: float = 12.0, training: bool = False, runtime: str = "torch") -> Agent:
    """Turn an agent spec into an `Agent`; an agent (any callable) is returned as it is.

    `runtime` (one of `selforacle.runtimes.RUNTIMES`) is where a driving network runs: it applies
    to a `torch.nn.Module` and to specs of driving models (see `selforacle.sdc.agent.load_agent`).

    A `torch.nn.Module` is a driving network taking the built-in models' preprocessed batch (see
    `selforacle.sdc.agent.module_agent`); 'expert' is the pure-pursuit driver (with edge recoveries only in
    training mode); 'constant:S' steers S; anything else goes to `selforacle.sdc.agent.load_agent`.
    """
    if is_torch_module(spec):
        from selforacle.sdc.agent import module_agent, with_agent_runtime

        return with_agent_runtime(module_agent(spec, speed_limit=speed_limit), runtime)
    if callable(spec):
        return spec
    text = str(spec)
    if text == "expert":
        return ExpertDriver(track, speed_limit=speed_limit, seed=seed, fps=fps,
                            noise=1.0 if training else 0.5, recoveries=training)
    if text.startswith("constant:"):
        try:
            value = float(text.split(":", 1)[1])
        except ValueError:
            raise SelfOracleError(f"bad agent {text!r}: expected constant:STEERING with a number in [-1, 1]") from None
        if not -1.0 <= value <= 1.0:
            raise SelfOracleError(f"bad agent {text!r}: constant steering must be in [-1, 1]")
        return ConstantAgent(value, speed_limit=speed_limit)
    try:
        from selforacle.sdc.agent import load_agent
    except ImportError as exc:
        raise SelfOracleError(f"agent {text!r} needs a driving model, but selforacle.sdc.agent cannot be "
                              f"imported ({exc}); use 'expert' or 'constant:STEERING'") from None
    return load_agent(text, speed_limit=speed_limit, runtime=runtime)
