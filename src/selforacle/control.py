"""What drives the car, frame by frame: the `Agent` and `Oracle` protocols and the one control step.

An agent is any callable ``agent(frame, telemetry) -> (steering, throttle)``: `frame` the centre camera, uint8
(160, 320, 3) RGB (None when the simulator does not render), `telemetry` a mapping with at least ``speed``
[mph]; steering in [-1, 1] (positive = right), throttle in [-1, 1] (negative = brake). An agent may have a
``reset()``, called when the car restarts or a new simulator connects (a driving model forgets its frame
history). An oracle scores each frame before the agent acts (`selforacle.oracle.OnlineOracle` is the one
SelfOracle ships) and is reset at the same moments.

`Controller.step` is the control step that both the embedded simulator's runner (`selforacle.sim.runner.drive`)
and the Udacity bridge (`selforacle.bridge.server.Bridge`) call: oracle, agent, then the healing policy
(`selforacle.healing`, the one owner of how healing changes throttle and brake). With `handover`, the policy's
`Takeover` says on which frames the fallback agent's command replaces the driving model's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from selforacle.alarms import OracleStep
from selforacle.healing import HealingPolicy, Takeover, limit_speed

__all__ = ["Agent", "Control", "Controller", "Oracle", "Resettable", "Snapshotting", "reset"]


@runtime_checkable
class Agent(Protocol):
    """A driver: ``agent(frame, telemetry) -> (steering, throttle)``; an optional ``reset()`` (see `Resettable`)."""

    def __call__(self, frame: np.ndarray | None, telemetry: Mapping[str, Any], /) -> tuple[float, float]: ...


@runtime_checkable
class Oracle(Protocol):
    """What the runner and the bridge call on an online oracle: score one frame, start a new stream."""

    def step(self, frame: np.ndarray, /) -> OracleStep: ...

    def reset(self) -> None: ...


@runtime_checkable
class ReadsTelemetry(Protocol):
    """An oracle that says whether its monitor reads the car's telemetry (`selforacle.oracle.OnlineOracle`): when
    `needs_telemetry` is True the `Controller` passes `step(frame, telemetry)`."""

    @property
    def needs_telemetry(self) -> bool: ...


@runtime_checkable
class Attaching(Protocol):
    """An oracle that needs the simulator it runs on and the `Controller` it serves (a look-ahead reference rolls
    the driving model out): `selforacle.sim.runner.drive` attaches it before the first frame."""

    def attach(self, sim: Any, controller: Any, /) -> None: ...


@runtime_checkable
class Resettable(Protocol):
    """Anything with a ``reset()``: an agent with a frame history, an oracle, a misbehaviour tracker."""

    def reset(self) -> None: ...


@runtime_checkable
class Snapshotting(Protocol):
    """An agent whose state (its frame history) can be saved and put back: what a look-ahead rollout needs."""

    def snapshot(self) -> Any: ...

    def restore(self, state: Any, /) -> None: ...


def reset(*parts: object) -> None:
    """Call ``reset()`` on each of `parts` that has one (None and parts without one are skipped)."""
    for part in parts:
        if isinstance(part, Resettable):
            part.reset()


@dataclass(frozen=True)
class Control:
    """One frame's command and what the oracle said about the frame.

    steering in [-1, 1], throttle >= 0 and brake in [0, 1] (Udacity's recording convention), `step` the
    oracle's step (None without an oracle), `healing` whether the healing policy acted on this frame and
    `fallback` whether the fallback driver's command was applied (`handover`, after the takeover delay).
    """

    steering: float
    throttle: float
    brake: float
    step: OracleStep | None = None
    healing: bool = False
    fallback: bool = False

    @property
    def alarm(self) -> bool:
        return self.step is not None and self.step.alarm

    @property
    def confidence(self) -> int:
        """What the modified Udacity simulator is told: -1 on every frame healing acts on (with `handover`: the
        person at the simulator takes the wheel), else the oracle's confidence (1 normal, 0 warning, -1 alarm), 1
        without an oracle."""
        if self.healing:
            return -1
        return self.step.confidence if self.step is not None else 1

    @property
    def loss(self) -> float:
        """The oracle's raw error of the frame (0 while undefined or without an oracle)."""
        return self.step.loss if self.step is not None and self.step.loss is not None else 0.0


#: The "last command" at the start of a stream.
NO_COMMAND: dict[str, float] = {"steering": 0.0, "throttle": 0.0, "brake": 0.0}


def _clip(value: float) -> float:
    return min(1.0, max(-1.0, value))


class Controller:
    """An agent, an optional oracle and a healing policy, stepped once per frame.

    Parameters
    ----------
    agent : an `Agent`.
    oracle : an `Oracle`, or None to drive without a monitor.
    healing : the healing action ('none', 'slow', 'stop', 'handover'), for as long as the oracle's alarm episode
        lasts.
    speed_limit : [mph] above which the command brakes (None: the agent's throttle is applied as it is).
    fallback : the `Agent` that drives during `handover` once `takeover_frames` of the episode have passed; it
        is asked on every frame, so one with a frame history has it when it takes over. None: the driving
        model's command under 'slow' stays (the bridge: the person at the simulator takes the wheel).
    takeover_frames : frames of an episode before the fallback drives (`selforacle.healing.takeover_frames`).
    """

    def __init__(self, agent: Agent, oracle: Oracle | None = None, *, healing: str = "none",
                 speed_limit: float | None = None, fallback: Agent | None = None, takeover_frames: int = 0) -> None:
        self.policy = HealingPolicy(healing)
        if healing != "none" and oracle is None:
            raise ValueError("self-healing needs an oracle (a monitor)")
        if fallback is not None and healing != "handover":
            raise ValueError("a fallback driver drives only with healing 'handover'")
        self.agent = agent
        self.oracle = oracle
        self.healing = healing
        self.speed_limit = speed_limit
        self.fallback = fallback
        self.takeover = Takeover(takeover_frames)
        #: The driving model's own command of the frame before (what a telemetry-reading oracle is given); zeros at
        #: a stream's start.
        self._last_command = dict(NO_COMMAND)

    def step(self, frame: np.ndarray | None, telemetry: Mapping[str, Any]) -> Control:
        """Score `frame` (oracle), ask the agent (and the fallback, if any), apply the healing policy; ValueError
        if an agent's command is not finite (steering and throttle are clipped to [-1, 1])."""
        step = self._score(frame, telemetry)
        steering, throttle = _command(self.agent, frame, telemetry)
        speed = float(telemetry["speed"])
        # a telemetry-reading oracle forecasts the driving model's failures from what the model does: it is given
        # the model's own command, not the healed one or the fallback's (its training runs knew no healing)
        self._last_command = dict(zip(("steering", "throttle", "brake"), self._unhealed(steering, throttle, speed),
                                      strict=True))
        healing = self.policy.active(step)
        takes_over = (self.policy.action == "handover"
                      and self.takeover.push(healing, bool(step is not None and step.episode_start)))
        if self.fallback is not None:
            backup = _command(self.fallback, frame, telemetry)
            if takes_over:
                steering, throttle = backup
                throttle, brake = limit_speed(throttle, speed, self.speed_limit)
                return Control(steering, throttle, brake, step, True, True)
        throttle, brake = self.policy.control(throttle, speed, step, speed_limit=self.speed_limit)
        return Control(steering, throttle, brake, step, healing)

    def model_command(self, frame: np.ndarray | None, telemetry: Mapping[str, Any]) -> tuple[float, float, float]:
        """(steering, throttle, brake) the driving model gives with no healing: what it does once in control (a
        look-ahead reference rolls it out, `selforacle.study.healing_bound.LookaheadForesight`)."""
        steering, throttle = _command(self.agent, frame, telemetry)
        return self._unhealed(steering, throttle, float(telemetry["speed"]))

    def _unhealed(self, steering: float, throttle: float, speed: float) -> tuple[float, float, float]:
        throttle, brake = self.policy.control(throttle, speed, None, speed_limit=self.speed_limit)
        return steering, throttle, brake

    def _score(self, frame: np.ndarray | None, telemetry: Mapping[str, Any]) -> OracleStep | None:
        """The oracle's step for `frame`; one that reads telemetry (the forecaster) gets the speed now and the
        driving model's command of the frame before."""
        if self.oracle is None:
            return None
        if isinstance(self.oracle, ReadsTelemetry) and self.oracle.needs_telemetry:
            return self.oracle.step(frame, {"speed": float(telemetry["speed"]), **self._last_command})
        return self.oracle.step(frame)

    def reset(self) -> None:
        """A new stream (the car restarted, a simulator connected): the agents' history and the oracle's window
        and alarm episode are forgotten, and a handover ends with the episode."""
        self._last_command = dict(NO_COMMAND)
        reset(self.agent, self.fallback, self.oracle, self.takeover)


def _command(agent: Agent, frame: np.ndarray | None, telemetry: Mapping[str, Any]) -> tuple[float, float]:
    """(steering, throttle) of `agent`, clipped to [-1, 1]; ValueError when not finite."""
    steering, throttle = (float(v) for v in agent(frame, telemetry))
    if not (math.isfinite(steering) and math.isfinite(throttle)):
        raise ValueError(f"agent returned steering={steering}, throttle={throttle}")
    return _clip(steering), _clip(throttle)
