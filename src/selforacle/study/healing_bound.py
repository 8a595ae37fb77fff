"""A perfect monitor for the closed loop: alarms on a fixed schedule, the open-loop run's anomalous windows.

The upper bound of what a healing policy can prevent when the alarms come exactly where the evaluation wants
them (`benchmarks/bench_healing_bound.py`). The episodes follow the online oracle's rule (`selforacle.alarms`).

`LookaheadForesight` is the closed loop's foresight reference: the schedule says when an episode starts, and
where the episode would end (control would return to the driving model) it looks ahead. It rolls the driving
model out from the simulator's current state for `horizon` frames and keeps the alarm on while that rollout
misbehaves, then comes back to the state it left. So a handover does not end in the middle of the curve that the
model fails on. Once a handover has changed the run, the schedule no longer says where the model fails: from the
first episode on, the oracle also rolls out every `stride` frames while the driving model is in control, and
alarms where that rollout misbehaves. The oracle reads the simulator, so it is a reference, never a monitor.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from selforacle.alarms import Episodes
from selforacle.control import Snapshotting
from selforacle.errors import SelfOracleError
from selforacle.evaluation.safety_cost import foresight_alarms  # noqa: F401  (its old home)
from selforacle.oracle import OracleStep


class ForesightOracle:
    """An `Oracle` (step, reset) that ignores the frame and alarms on a fixed per-frame schedule."""

    def __init__(self, schedule: np.ndarray, healing_frames: int) -> None:
        self.schedule = np.asarray(schedule, dtype=bool)
        self.position = 0
        self._episodes = Episodes(healing_frames)

    def scheduled(self) -> bool:
        """The schedule's alarm for the frame being stepped (False past its end)."""
        return bool(self.position < len(self.schedule) and self.schedule[self.position])

    def step(self, frame: np.ndarray) -> OracleStep:
        return self._push(self.scheduled())

    def _push(self, alarm: bool) -> OracleStep:
        self.position += 1
        healing = self._episodes.push(alarm)
        return OracleStep(loss=float(alarm), score=float(alarm), state="alarm" if alarm else "normal",
                          threshold=1.0, healing=healing, episode_start=self._episodes.started)

    def reset(self) -> None:
        self._episodes.reset()  # a restart ends the episode; the schedule keeps counting frames


class LookaheadForesight(ForesightOracle):
    """`ForesightOracle` that, where its episode would end, holds the alarm while the driving model, given control
    back now, would misbehave within `horizon` frames (a rollout on the attached simulator, `attach`). After its
    first episode it also rolls out every `stride` frames of the driving model's control (None: never), so a
    failure that the changed run meets away from the schedule is foreseen `horizon - stride` frames or more ahead."""

    def __init__(self, schedule: np.ndarray, healing_frames: int, horizon: int, stride: int | None = None) -> None:
        super().__init__(schedule, healing_frames)
        if int(horizon) < 1:
            raise ValueError(f"horizon must be at least 1 frame, got {horizon}")
        if stride is not None and not 1 <= int(stride) <= int(horizon):
            raise ValueError(f"stride must lie in [1, horizon={horizon}] frames, got {stride}")
        self.horizon = int(horizon)
        self.stride = None if stride is None else int(stride)
        self._since_rollout = 0
        self.rollouts = 0
        self._sim: Any = None
        self._controller: Any = None

    def attach(self, sim: Any, controller: Any) -> None:
        """The simulator the run drives and its `selforacle.control.Controller` (whose driving model is rolled
        out); called by `selforacle.sim.runner.drive`."""
        agent = controller.agent
        if not isinstance(agent, Snapshotting):
            raise SelfOracleError(f"the look-ahead foresight reference needs a driving model with snapshot() and "
                                  f"restore() (its frame history); {agent!r} has none")
        self._sim, self._controller = sim, controller

    def step(self, frame: np.ndarray) -> OracleStep:
        alarm = self.scheduled()
        if not alarm and self._sim is not None and (self._episodes.ends_on_calm or self._shadow_due()):
            alarm = self.model_misbehaves(frame)
        return self._push(alarm)

    def _shadow_due(self) -> bool:
        """True on every `stride`-th frame of the driving model's control after the first episode."""
        if self.stride is None or self._episodes.count == 0 or self._episodes.active:
            self._since_rollout = 0
            return False
        self._since_rollout += 1
        return self._since_rollout % self.stride == 0

    def model_misbehaves(self, frame: np.ndarray | None) -> bool:
        """True when the driving model, in control from the current frame on, misbehaves within `horizon`
        frames; the simulator and the model's state are restored afterwards."""
        sim, controller = self._sim, self._controller
        saved, history = sim.snapshot(), controller.agent.snapshot()
        self.rollouts += 1
        try:
            telemetry = sim.telemetry
            for _ in range(self.horizon):
                frames, telemetry = sim.step(*controller.model_command(frame, telemetry))
                if telemetry["misbehaviour"]:
                    return True
                frame = frames.get("center")
            return False
        finally:
            sim.restore(saved)
            controller.agent.restore(history)
