"""The simulator as a `gymnasium.Env` ("SelfOracle/Driving-v0"): centre frames in, steering and throttle out.

Observation: the centre camera, uint8 (160, 320, 3) RGB. Action: float32 [steering, throttle] in [-1, 1]^2
(positive steering turns right, negative throttle brakes). Reward: metres of progress along the driving
direction this step. An episode terminates at the first misbehaviour (OBE or crash; ACODS's automatic restart
is not used) and is truncated after `max_episode_steps`. `info` carries misbehaviour flags, cte, speed,
condition, intensity and the rest of the simulator's telemetry.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from selforacle.sim.simulator import FRAME_SHAPE, Simulator

ENV_ID = "SelfOracle/Driving-v0"


class DrivingEnv(gym.Env):
    """Gymnasium wrapper of `Simulator` (one track, one condition, one direction)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 12}

    def __init__(self, track: str = "lake", condition: str = "nominal", direction: str = "normal",
                 render_mode: str | None = None, max_episode_steps: int = 2000, fps: float = 12.0) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.observation_space = spaces.Box(0, 255, FRAME_SHAPE, dtype=np.uint8)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.max_episode_steps = max_episode_steps
        self._config = {"track": track, "condition": condition, "direction": direction, "fps": fps}
        self.sim = Simulator(track, condition, direction, fps=fps, cameras=("center",), render=True)
        self._frame = np.zeros(FRAME_SHAPE, np.uint8)
        self._steps = 0

    def _info(self, telemetry: dict[str, Any]) -> dict[str, Any]:
        keys = ("misbehaviour", "obe", "crashed", "cte", "speed", "condition", "intensity", "daylight", "lap",
                "time_s", "frame", "progress", "x", "y", "yaw")
        return {k: telemetry[k] for k in keys}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.sim.reseed(int(self.np_random.integers(2**31 - 1)))
        frames, telemetry = self.sim.reset()
        self._frame = frames["center"]
        self._steps = 0
        return self._frame, self._info(telemetry)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(2), -1.0, 1.0)
        before = self.sim.progress
        frames, telemetry = self.sim.step(float(a[0]), float(a[1]))
        self._frame = frames["center"]
        self._steps += 1
        reward = float(self.sim.progress - before)
        terminated = bool(telemetry["misbehaviour"])
        truncated = self._steps >= self.max_episode_steps
        return self._frame, reward, terminated, truncated, self._info(telemetry)

    def render(self) -> np.ndarray | None:
        return self._frame.copy() if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        self.sim.close()


def register_env() -> None:
    """Register "SelfOracle/Driving-v0" with gymnasium (safe to call more than once)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="selforacle.sim.env:DrivingEnv", max_episode_steps=2000)
