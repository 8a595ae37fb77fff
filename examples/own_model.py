"""Drive the embedded simulator with your own driving model: a torch.nn.Module, or any callable agent.

    python examples/own_model.py [OUT_DIR]

Nothing in the package is edited: a `torch.nn.Module` that takes the built-in models' preprocessed batch
((N, 3, 66, 200) float32 YUV in [0, 255], DAVE-2's crop and resize) and returns the steering is wrapped with that
preprocessing and the paper's throttle rule (`selforacle.sdc.agent.module_agent`, done by `run_simulation`
itself); a callable following `selforacle.control.Agent` drives as it is. Each drives 4 simulated seconds of
lake, headless, recorded to OUT_DIR/model and OUT_DIR/callable; OUT_DIR/summary.json holds both run summaries.
"""

import sys
import tempfile
from pathlib import Path

import torch
from torch import nn

from selforacle.control import Agent
from selforacle.fileio import atomic_write_json
from selforacle.sim import run_simulation


class TinyNet(nn.Module):
    """A user's (untrained) driving network: average-pool the YUV batch, one linear layer, tanh."""

    def __init__(self) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.AvgPool2d(4), nn.Flatten(), nn.Linear(3 * 16 * 50, 1), nn.Tanh())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return 0.1 * self.net(x / 127.5 - 1.0).squeeze(1)  # small steering: an untrained net near the centre


class Cruise:
    """A user's agent without a network: steer slightly left, keep 15 mph; `reset` is called on restarts."""

    def __init__(self) -> None:
        self.frames = self.restarts = 0

    def __call__(self, frame, telemetry) -> tuple[float, float]:
        self.frames += 1
        return -0.02, (0.6 if float(telemetry["speed"]) < 15.0 else 0.0)

    def reset(self) -> None:
        self.restarts += 1

    def __repr__(self) -> str:
        return "Cruise()"


out = Path(sys.argv[1]) if len(sys.argv) > 1 and sys.argv[1] else Path(tempfile.mkdtemp(prefix="selforacle-own-model-"))
torch.manual_seed(0)
cruise = Cruise()
assert isinstance(cruise, Agent)  # the protocol is runtime-checkable
summaries = {}
for name, agent in (("model", TinyNet().eval()), ("callable", cruise)):
    s = run_simulation("lake", "nominal", 1, agent, out / name, max_seconds=4, progress=False)
    summaries[name] = s.to_dict()
    print(f"{name}: {s.extra['agent']} drove {s.frames} frames, {s.extra['distance_m']:.1f} m, {s.obes} OBEs, "
          f"{s.crashes} crashes; recording in {out / name}")
atomic_write_json(out / "summary.json", summaries)
print(f"the callable agent was called {cruise.frames} times; summaries in {out / 'summary.json'}")
