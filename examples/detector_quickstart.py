"""Detector quickstart: train a monitor on a Udacity-format recording, score a simulated run, plot its timeline.

    python examples/detector_quickstart.py [NOMINAL_RECORDING] [OUT.png]

Without a recording it drives one itself (a few seconds of the embedded simulator, expert driver, lake).
"""

import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from selforacle import Monitor  # noqa: E402
from selforacle.data.recordings import load_frames, read_recording  # noqa: E402
from selforacle.sim import run_simulation  # noqa: E402

args = [*sys.argv[1:], "", ""]
work = Path(tempfile.mkdtemp(prefix="selforacle-quickstart-"))
nominal = Path(args[0]) if args[0] else work / "nominal"
if not args[0]:  # a tiny recording of nominal driving
    run_simulation("lake", "nominal", 1, "expert", nominal, max_seconds=6, progress=False)
frames, _, _ = load_frames(read_recording(nominal))              # raw RGB uint8 frames, (N, 160, 320, 3)
monitor = Monitor("sae", epochs=5, epsilon=0.05).fit(frames)

# a simulated run in fog: score every frame, alarm where the filtered error exceeds theta
run_simulation("lake", "fog", 1, "expert", work / "fog", max_seconds=6, progress=False)
test, _, _ = load_frames(read_recording(work / "fog"))
errors, alarms = monitor.decision_function(test), monitor.predict(test)

fig, ax = plt.subplots(figsize=(8, 3))
ax.plot(errors, label="error")
ax.plot(monitor.filtered(errors), label=f"filtered (k={monitor.filter_k_})")
ax.axhline(monitor.threshold(), color="red", ls="--", label="theta (epsilon=0.05)")
ax.fill_between(range(len(alarms)), 0, 1, where=alarms, transform=ax.get_xaxis_transform(), alpha=0.15, label="alarm")
ax.set(xlabel="frame", ylabel="reconstruction error")
ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1))
out = Path(args[1]) if args[1] else work / "timeline.png"
fig.savefig(out, dpi=150, bbox_inches="tight")
print(f"{len(test)} frames, {int(alarms.sum())} alarms, theta={monitor.threshold():.4g}; timeline: {out}")
