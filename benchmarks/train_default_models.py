"""Produce the shipped default weights (src/selforacle/weights/{dave2,epoch,chauffeur}.pt) in one command.

    .venv/bin/python benchmarks/train_default_models.py [--data DIR] [--laps 2] [--models dave2 epoch chauffeur]

1. Nominal training data: every track in both directions, `--laps` laps each, three cameras, recorded by the
   simulator's expert driver into DIR/<track>-<direction>/ (default runs/sdc-training, git-ignored) (skipped when that recording is already there). It
   uses `selforacle sim collect` when the simulator provides it, else drives the expert itself with
   `selforacle.sim.simulator.Simulator` (same format, same columns).
2. Each model is trained on all six recordings with the settings below and written to the package's weights
   folder; the training time is printed and stored in each file's metadata (`selforacle sdc info FILE`).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WEIGHTS = ROOT / "src" / "selforacle" / "weights"
#: Settings of the default models: (epochs, samples per epoch, subsample, extra model params).
SETTINGS: dict[str, dict] = {
    "dave2": {"epochs": 12, "samples_per_epoch": 12000},
    "epoch": {"epochs": 8, "samples_per_epoch": 6000},
    "chauffeur": {"epochs": 8, "samples_per_epoch": 1500, "batch_size": 16},
}


def _collect_with_expert(track: str, direction: str, laps: int, out: Path, seed: int) -> None:
    """Fallback collector: the simulator's expert driver, three cameras, Udacity format with SIM_COLUMNS."""
    from tqdm import tqdm

    from selforacle.data.recordings import SIM_COLUMNS, RecordingWriter
    from selforacle.sim.expert import ExpertDriver
    from selforacle.sim.simulator import Simulator

    tmp = out.with_name(out.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    with Simulator(track, "nominal", direction, seed=seed, cameras=("center", "left", "right")) as sim:
        frames, tel = sim.reset()
        expert = ExpertDriver(sim.track, seed=seed, fps=sim.fps)
        bar = tqdm(total=laps, desc=f"collect {track}-{direction}", unit="lap")
        with RecordingWriter(tmp, SIM_COLUMNS) as writer:
            while sim.laps_completed < laps:
                steering, throttle = expert(frames["center"], tel)
                writer.write(frames["center"], frames["left"], frames["right"], steering=steering,
                             throttle=throttle, brake=0.0, speed=tel["speed"],
                             **{c: tel[c] for c in SIM_COLUMNS if c in tel})
                frames, tel = sim.step(steering, throttle)
                if tel["restarted"]:
                    expert.reset()
                bar.n = sim.laps_completed
                bar.refresh()
        bar.close()
    tmp.rename(out)


def collect(data: Path, laps: int) -> list[Path]:
    """Record nominal driving on every track in both directions; returns the recording folders."""
    from selforacle.sim.tracks import DIRECTIONS, TRACKS

    dirs = []
    for t, track in enumerate(TRACKS):
        for d, direction in enumerate(DIRECTIONS):
            out = data / f"{track}-{direction}"
            dirs.append(out)
            if (out / "driving_log.csv").is_file():
                continue
            try:
                import selforacle.commands.sim  # noqa: F401  # the simulator's own collector when it exists
                has_collect = True
            except ImportError:
                has_collect = False
            if has_collect:
                subprocess.run([sys.executable, "-m", "selforacle.cli", "sim", "collect", "--track", track,
                                "--laps", str(laps), "--direction", direction, "--out", str(out)], check=True)
            else:
                _collect_with_expert(track, direction, laps, out, seed=10 * t + d)
    return dirs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=ROOT / "runs" / "sdc-training")
    parser.add_argument("--laps", type=int, default=2)
    parser.add_argument("--models", nargs="+", default=list(SETTINGS))
    parser.add_argument("--out", type=Path, default=WEIGHTS)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()

    from selforacle.sdc.training import TrainingConfig, train_and_save

    dirs = collect(args.data, args.laps)
    args.out.mkdir(parents=True, exist_ok=True)
    for name in args.models:
        settings = dict(SETTINGS[name])
        cfg = TrainingConfig(seed=args.seed, threads=args.threads, **settings)
        started = time.perf_counter()
        summary = train_and_save(name, dirs, args.out / f"{name}.pt", cfg)
        print(f"{name}: {summary['epochs_run']} epochs, best val MSE {summary['best_val_loss']:.4f}, "
              f"training {summary['seconds']:.0f} s + loading {summary['load_seconds']:.0f} s "
              f"(wall {time.perf_counter() - started:.0f} s, {summary['torch_threads']} threads)", flush=True)


if __name__ == "__main__":
    main()
