"""Plug in your own monitor: subclass the monitor base, register it under a new id, fit, save, load and score.

    python examples/own_monitor.py [OUT_DIR]

Nothing in the package is edited. `ColourShift` implements the four methods of `selforacle.monitors.base.Monitor`
(the base owns the calibration split, the gamma threshold, the filter and the file format) and is registered
as "colour-shift" with `selforacle.monitors.register`, so `make`, `load_monitor` and the scoring pipeline
know it. It is fitted on a small synthetic nominal recording (OUT_DIR/nominal), saved to
OUT_DIR/colour-shift.pt, loaded back, and scores two recordings (OUT_DIR/nominal-test and the darkened
OUT_DIR/dark) into OUT_DIR/SCORES.csv, the format `selforacle evaluate` reads.
"""

import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from selforacle.fileio import atomic_write_csv
from selforacle.monitors import load_monitor, make, register
from selforacle.monitors.base import Monitor
from selforacle.monitors.pipeline import load_training_frames, score_recording
from selforacle.sim.synthetic import darken, road_frames, write_recording


class ColourShift(Monitor):
    """How far a prepared frame's mean colour lies from the nominal frames' mean colour (a user's toy monitor)."""

    kind = "colour-shift"

    def _fit(self, frames: np.ndarray, groups: np.ndarray, progress: bool) -> dict:
        self.colour_ = frames.reshape(-1, frames.shape[-1]).astype(np.float64).mean(axis=0)
        return {"epochs": 0}

    def _score(self, frames: np.ndarray, groups: np.ndarray) -> np.ndarray:
        colours = np.asarray(frames, dtype=np.float64).mean(axis=(1, 2))
        return np.linalg.norm(colours - self.colour_, axis=1)

    def _state_dict(self) -> dict:
        return {"colour": torch.from_numpy(self.colour_)}

    def _load_state_dict(self, state: dict) -> None:
        self.colour_ = state["colour"].numpy()


register("colour-shift", f"{__name__}:ColourShift", description="distance of the mean colour from the nominal one")

out = Path(sys.argv[1]) if len(sys.argv) > 1 and sys.argv[1] else Path(tempfile.mkdtemp(prefix="selforacle-own-monitor-"))
drive = road_frames(200, seed=1)  # one synthetic drive: 120 frames to fit on, 40 to test, 40 darkened (dusk)
write_recording(out / "nominal", drive[:120])
write_recording(out / "nominal-test", drive[120:160])
write_recording(out / "dark", darken(drive[160:], 0.5))

monitor = make("colour-shift", seed=0)
data = load_training_frames(monitor, [out / "nominal"])
monitor.fit(data.frames, data.groups)
monitor.save(out / "colour-shift.pt")
loaded = load_monitor(out / "colour-shift.pt")  # the registry finds the kind again
tables = [score_recording(loaded, out / name, epsilon=0.05)[0] for name in ("nominal-test", "dark")]
scores = pd.concat(tables, ignore_index=True)
atomic_write_csv(out / "SCORES.csv", scores)
alarms = scores.groupby("run", sort=False)["alarm"].sum().astype(int).to_dict()
print(f"{type(loaded).__name__} ({loaded.kind}): theta={loaded.threshold(0.05):.4g}, filter k={loaded.filter_k_}; "
      + ", ".join(f"{run}: {n}/{(scores['run'] == run).sum()} alarms" for run, n in alarms.items())
      + f"; scores in {out / 'SCORES.csv'}")
