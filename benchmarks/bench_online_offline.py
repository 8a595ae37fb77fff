"""Does the oracle that runs score what the offline study scores? End to end, through the CLI.

    .venv/bin/python -m benchmarks.bench_online_offline [--work DIR] [--kinds sae,lstm,forecaster]
                                                        [--seconds 150] [--track mountain] [--condition snow]

1. Training data: the expert's nominal lap of lake (`sim collect`); DAVE-2's labelled runs for the forecaster
   (`sim run`: nominal lake and jungle, snow on mountain and fog on jungle, `--seconds` each).
2. Each kind is trained (`monitor train`; the forecaster on the DAVE-2 runs, image and telemetry).
3. DAVE-2 drives `--track` under `--condition` for `--seconds` with the monitor attached (`sim run --monitor`):
   the car misbehaves and restarts, the oracle resets at each restart, and the recording keeps the online
   loss, score and alarm of every frame.
4. `monitor score` scores that recording offline; the two are compared frame by frame: the frames left unscored,
   the losses within 0.1% (relative), the alarms.

Results go to benchmarks/results-online-offline.md. Stages whose output is already in --work are reused.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from benchmarks.common import publish
from selforacle.restarts import restart_segments

KINDS = ("sae", "lstm", "forecaster")
#: Relative tolerance of a loss's agreement (0.1%), and the absolute floor for losses near 0.
RTOL, ATOL = 1e-3, 1e-9
#: DAVE-2's labelled training runs of the forecaster: (track, condition, seed).
FORECASTER_RUNS = (("lake", "nominal", 1), ("jungle", "nominal", 2), ("mountain", "snow", 3), ("jungle", "fog", 4))


def cli(*args: str) -> float:
    """Run `selforacle ARGS` (quiet) with this interpreter's package; returns the wall seconds."""
    started = time.perf_counter()
    code = "import sys; from selforacle.cli import main; sys.exit(main())"
    subprocess.run([sys.executable, "-c", code, "-q", *args], check=True)
    return time.perf_counter() - started


def once(out: Path, *args: str) -> None:
    """`cli(*args)` unless `out` already exists (a kept --work folder)."""
    if not out.exists():
        cli(*args)


def prepare(work: Path, kinds: list[str], seconds: float) -> dict[str, Path]:
    """Record the training data and train each kind; returns kind -> monitor file."""
    nominal = work / "nominal-lake"
    once(nominal, "sim", "collect", "--track", "lake", "--laps", "1", "--out", str(nominal))
    files = {}
    for kind in kinds:
        file = work / f"{kind}.pt"
        if kind == "forecaster":
            runs = []
            for track, condition, seed in FORECASTER_RUNS:
                run = work / f"dave2-{track}-{condition}"
                once(run, "sim", "run", "--agent", "dave2", "--track", track, "--condition", condition,
                     "--max-seconds", str(seconds), "--laps", "9", "--seed", str(seed), "--out", str(run))
                runs.append(str(run))
            once(file, "monitor", "train", "--kind", "forecaster", "--driving-model", "dave2", "--data", *runs,
                 "--out", str(file))
        else:
            once(file, "monitor", "train", "--kind", kind, "--data", str(nominal), "--out", str(file))
        files[kind] = file
    return files


def compare(online: pd.DataFrame, offline: pd.DataFrame) -> dict[str, float | int]:
    """Frame-by-frame agreement of the online recording's loss/alarm with the offline scores."""
    a = pd.to_numeric(online["loss"], errors="coerce").to_numpy(dtype=float)
    b = offline["loss"].to_numpy(dtype=float)
    if len(a) != len(b):
        raise SystemExit(f"online has {len(a)} frames, offline {len(b)}")
    both = np.isfinite(a) & np.isfinite(b)
    close = np.abs(a[both] - b[both]) <= RTOL * np.abs(b[both]) + ATOL
    alarm_on = pd.to_numeric(online["alarm"], errors="coerce").fillna(0).to_numpy(dtype=int)
    alarm_off = offline["alarm"].to_numpy(dtype=int)
    mis = online["misbehaviour"].to_numpy() if "misbehaviour" in online else None
    restarts = int(restart_segments(mis, len(a)).max(initial=0))  # the streams the rule cuts the run into, less one
    return {
        "frames": len(a), "restarts": restarts, "scored": int(both.sum()),
        "unscored_differ": int((np.isfinite(a) != np.isfinite(b)).sum()),
        "loss_agree": float(close.mean()) if both.any() else float("nan"),
        "max_rel": float(np.max(np.abs(a[both] - b[both]) / np.maximum(np.abs(b[both]), ATOL))) if both.any() else 0.0,
        "alarm_agree": float((alarm_on == alarm_off).mean()),
        "alarms_online": int(alarm_on.sum()), "alarms_offline": int(alarm_off.sum()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=None, help="kept working folder (default: a temporary one)")
    parser.add_argument("--kinds", default=",".join(KINDS))
    parser.add_argument("--seconds", type=float, default=150.0)
    parser.add_argument("--track", default="mountain")
    parser.add_argument("--condition", default="snow")
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    kinds = [k.strip() for k in args.kinds.split(",") if k.strip()]
    with tempfile.TemporaryDirectory() as scratch:
        work = args.work or Path(scratch)
        work.mkdir(parents=True, exist_ok=True)
        files = prepare(work, kinds, args.seconds)
        rows = []
        for kind, file in files.items():
            run = work / f"online-{kind}"
            drive_s = 0.0
            if not run.exists():
                drive_s = cli("sim", "run", "--agent", "dave2", "--track", args.track, "--condition", args.condition,
                              "--laps", "9", "--max-seconds", str(args.seconds), "--seed", str(args.seed),
                              "--monitor", str(file), "--out", str(run))
            scores = work / f"offline-{kind}.csv"
            score_s = cli("monitor", "score", "--monitor", str(file), "--data", str(run), "--out", str(scores))
            r = compare(pd.read_csv(run / "driving_log.csv"), pd.read_csv(scores))
            rows.append([kind, r["frames"], r["restarts"], r["scored"], r["unscored_differ"],
                         f"{100 * r['loss_agree']:.2f}%", f"{r['max_rel']:.2e}", f"{100 * r['alarm_agree']:.2f}%",
                         f"{r['alarms_online']} / {r['alarms_offline']}",
                         f"{drive_s:.0f}" if drive_s else "kept", f"{score_s:.0f}"])
    intro = (f"DAVE-2 drives {args.track} under {args.condition} for {args.seconds:.0f} simulated seconds (seed "
             f"{args.seed}) with each monitor attached (`sim run --monitor`, epsilon 0.05); the recording is then "
             "scored by `monitor score`. A loss agrees within 0.1% (relative); 'unscored differ' counts frames "
             "scored on one side only. SAE and LSTM are trained on the expert's nominal lap of lake, the forecaster "
             f"on DAVE-2's runs {', '.join(f'{t} {c}' for t, c, _ in FORECASTER_RUNS)} ({args.seconds:.0f} s each, "
             "image and telemetry). Targets: at least 99% of the losses and 99.5% of the alarms agree, the same "
             "frames unscored.")
    head = ["kind", "frames", "restarts", "scored", "unscored differ", "losses within 0.1%", "max relative diff",
            "alarms agree", "alarms online / offline", "drive s", "score s"]
    command = "python -m benchmarks.bench_online_offline " + " ".join(sys.argv[1:])
    publish("online-offline", "The online oracle against offline scoring, end to end", command.strip(), intro,
            head, rows)


if __name__ == "__main__":
    main()
