"""Produce the shipped default weights (src/selforacle/weights/{dave2,epoch,chauffeur}.pt) in one command.

    .venv/bin/python benchmarks/train_default_models.py [--data DIR] [--laps 1] [--models dave2 epoch chauffeur]

1. Nominal training data: the three named tracks and the training roads `TRAINING_ROADS` (road:1-9, three of
   each theme), both directions, `--laps` laps each, three cameras, recorded by the simulator's expert driver into
   DIR/<track>-<direction>/ (default runs/sdc-training, git-ignored; a recording already there is reused). It is
   what `selforacle sim collect --track T --laps N --direction D` does (`selforacle.sim.runner.collect`), one
   recording per track and direction, seed 10 * (position in the track list) + direction index.
2. The 24 recordings are loaded once (centre + side cameras), each model is trained on them with `SETTINGS`
   and written to the package's weights folder; the training time is printed and stored in each file's
   metadata (`selforacle sdc info NAME`). Models can be trained in separate processes (`--models epoch`):
   training is seeded, so the result does not depend on how the work is split.
"""

from __future__ import annotations

import argparse
import shutil
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WEIGHTS = ROOT / "src" / "selforacle" / "weights"
#: TrainingConfig overrides of the default models: bounded epochs so that each trains in minutes on 2 cores
#: (Chauffeur's samples are windows of 10 frames, each frame a target).
SETTINGS: dict[str, dict] = {
    "dave2": {"epochs": 6, "samples_per_epoch": 4000, "patience": 6},
    "epoch": {"epochs": 10, "samples_per_epoch": 4000, "patience": 10},
    "chauffeur": {"epochs": 10, "samples_per_epoch": 800, "batch_size": 16, "max_val_samples": 300, "patience": 10},
}
#: Side-camera steering correction of the default models. The simulator's side cameras sit 1 m off-centre and
#: its expert (pure pursuit, ~12 m look-ahead) answers a 1 m offset with about 0.08 steering; the original
#: 0.2 over-corrects here (with 0.2, DAVE-2 and Epoch hit the rail of the mountain hairpin; with 0.1 they did not).
CORRECTION = 0.1
#: The procedural roads the default models learn from, beside the named tracks (fresh roads are drawn outside
#: them: benchmarks/bench_fresh_roads.py).
TRAINING_ROADS = "road:1-9"


def training_tracks() -> tuple[str, ...]:
    """The named tracks, then the training roads."""
    from selforacle.sim.tracks import TRACKS, parse_tracks

    return (*TRACKS, *parse_tracks(TRAINING_ROADS))


def collect(data: Path, laps: int) -> list[Path]:
    """Record nominal driving on every training track in both directions; returns the recording folders."""
    from selforacle.sim.runner import collect as run_collect
    from selforacle.sim.tracks import DIRECTIONS

    dirs = []
    for t, track in enumerate(training_tracks()):
        for d, direction in enumerate(DIRECTIONS):
            out = data / f"{track.replace(':', '')}-{direction}"
            dirs.append(out)
            if (out / "driving_log.csv").is_file():
                continue
            partial = out.with_name(out.name + ".partial")
            shutil.rmtree(partial, ignore_errors=True)
            run_collect(track, laps, partial, direction=direction, seed=10 * t + d)
            partial.rename(out)
    return dirs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=ROOT / "runs" / "sdc-training")
    parser.add_argument("--laps", type=int, default=1)
    parser.add_argument("--models", nargs="+", default=list(SETTINGS))
    parser.add_argument("--out", type=Path, default=WEIGHTS)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()

    from selforacle.sdc.model_input import DrivingPreprocessing
    from selforacle.sdc.training import TrainingConfig, load_driving_data, train_model
    from selforacle.sdc.weights import save_model

    dirs = collect(args.data, args.laps)
    args.out.mkdir(parents=True, exist_ok=True)
    prep = DrivingPreprocessing()
    loading = time.perf_counter()
    data = load_driving_data(dirs, prep, steering_correction=CORRECTION)  # centre + side cameras, once
    load_s = round(time.perf_counter() - loading, 1)
    print(f"loaded {len(data.steering)} samples from {len(dirs)} recordings in {load_s:.0f} s", flush=True)
    for name in args.models:
        settings = dict(SETTINGS[name])
        cfg = TrainingConfig(seed=args.seed, threads=args.threads, steering_correction=CORRECTION, **settings)
        started = time.perf_counter()
        model, summary = train_model(name, data, cfg)
        summary["load_seconds"] = load_s
        save_model(args.out / f"{name}.pt", name, model, preprocessing=prep, training=summary)
        print(f"{name}: {summary['epochs_run']} epochs, best val MSE {summary['best_val_loss']:.4f}, "
              f"training {summary['seconds']:.0f} s + loading {summary['load_seconds']:.0f} s "
              f"(wall {time.perf_counter() - started:.0f} s, {summary['torch_threads']} threads)", flush=True)


if __name__ == "__main__":
    main()
