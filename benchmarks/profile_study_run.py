"""Where a study run's time goes, per frame: one open-loop grid run and one closed-loop run with a monitor (cProfile).

    .venv/bin/python -m benchmarks.profile_study_run [--model dave2] [--seconds 60] [--track lake]
                                                     [--condition snow]

One torch thread, one process (a study worker's view: the time to send a job to a worker and back is outside
it). cProfile with `time.process_time` as its timer gives each stage's cumulative CPU per frame:
physics and ACODS (`Simulator._physics`, ACODS's `check` inside it), the render (`Renderer.render`, all the run's
cameras), the camera's JPEG (`CameraFrame.of`: encode and decode), the driving model (`control._command`),
the monitor (`OnlineOracle.step`), the recording (`SimRecorder.write`) and the rest (Python overhead of the loop,
the telemetry, the controller). cProfile slows Python code more than native code, so the split, not the total,
is the figure. Results go to benchmarks/results-profile.md.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import tempfile
import time
from pathlib import Path

import torch

from benchmarks.common import publish
from benchmarks.frame_cost import RUNTIME, drive_run, sae_monitor

#: stage -> (file suffix, function name) whose cumulative time is the stage's.
STAGES: dict[str, tuple[str, str]] = {
    "physics + ACODS": ("sim/simulator.py", "_physics"),
    "  of which ACODS": ("sim/acods.py", "check"),
    "render": ("sim/renderer.py", "render"),
    "camera JPEG (encode + decode)": ("selforacle/jpeg.py", "of"),
    "driving model": ("selforacle/control.py", "_command"),
    "monitor (online oracle)": ("selforacle/oracle.py", "step"),
    "recording (CSV row, image file)": ("sim/recorder.py", "write"),
}


def _drive(model: str, track: str, condition: str, seconds: float, monitor, out: Path, prof=None) -> int:
    """Drive one run as a study worker does (`frame_cost.drive_run`, the networks on the study's runtime), with
    `prof` enabled around the driving; its frame count."""
    from selforacle.sdc.agent import load_agent

    agent = load_agent(model, runtime=RUNTIME)
    if prof is not None:
        prof.enable()
    try:
        return drive_run(agent, track, condition, seconds, monitor, out)
    finally:
        if prof is not None:
            prof.disable()


def profile_run(model: str, track: str, condition: str, seconds: float, monitor=None) -> dict[str, float]:
    """Per-frame CPU milliseconds of each stage of one run (with `monitor`: the closed loop, healing 'handover'),
    and the run's CPU per frame without the profiler."""
    with tempfile.TemporaryDirectory() as out:
        start = time.process_time()
        frames = _drive(model, track, condition, seconds, monitor, Path(out) / "plain")
        plain = 1000 * (time.process_time() - start) / frames
        prof = cProfile.Profile(timer=time.process_time)
        frames = _drive(model, track, condition, seconds, monitor, Path(out) / "profiled", prof)
    stats = pstats.Stats(prof).stats  # type: ignore[attr-defined]
    total = 1000 * sum(v[2] for v in stats.values()) / frames
    row = {"frames": frames, "without the profiler": plain, "total": total}
    for stage, (file, func) in STAGES.items():
        row[stage] = 1000 * sum(v[3] for (f, _, fn), v in stats.items() if f.endswith(file) and fn == func) / frames
    top = [row[s] for s in STAGES if not s.startswith("  ")]
    row["rest (loop, telemetry, controller)"] = total - sum(top)
    return row


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="dave2")
    ap.add_argument("--track", default="lake")
    ap.add_argument("--condition", default="snow")
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds of each run")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    runs = {"open loop (grid run)": profile_run(args.model, args.track, args.condition, args.seconds),
            "closed loop (SAE, handover)": profile_run(args.model, args.track, args.condition, args.seconds,
                                                       sae_monitor())}
    stages = [k for k in next(iter(runs.values())) if k not in ("frames", "without the profiler")]
    rows = [[stage, *(f"{r[stage]:.2f}" for r in runs.values()),
             *(f"{100 * r[stage] / r['total']:.0f}%" for r in runs.values())] for stage in stages]
    head = ["stage (CPU ms per frame)", *runs, *(f"share, {k.split(' (')[0]}" for k in runs)]
    counts = ", ".join(f"{k}: {r['frames']} frames" for k, r in runs.items())
    intro = (f"{args.model} on {args.track} under {args.condition}, {args.seconds:.0f} simulated seconds a run "
             f"({counts}), one process, one torch thread, "
             "cProfile with process time (its overhead inflates the Python stages; read the split). The closed "
             "loop records the driving log only, as the study's closed loop does. The driving network and the "
             "SAE run on the study's runtime. Without the profiler, a run's whole CPU per frame (start-up included) is "
             + ", ".join(f"{r['without the profiler']:.2f} ms ({k.split(' (')[0]})" for k, r in runs.items())
             + ".")
    publish("profile", "Where a study run's time goes", "python -m benchmarks.profile_study_run "
            f"--model {args.model} --track {args.track} --condition {args.condition} --seconds {args.seconds:g}",
            intro, head, rows)


if __name__ == "__main__":
    main()
