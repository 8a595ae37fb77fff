"""`selforacle sdc train|grid|info`: argument parsing only (the work is in `selforacle.sdc`)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from selforacle.commands import exits_cleanly, runtime_option
from selforacle.logs import show_progress
from selforacle.outputs import check_outputs, existing_folders

MODEL_NAMES = ("dave2", "epoch", "chauffeur")


@click.group()
def sdc() -> None:
    """Train the driving models (DAVE-2, Epoch, Chauffeur) and drive them over the grid of conditions."""


@sdc.command()
@click.option("--model", "name", required=True, type=click.Choice(MODEL_NAMES), help="Driving model to train.")
@click.option("--data", "data", required=True, multiple=True,
              help="Recording folder(s); several may follow one --data, or repeat --data.")
@click.argument("more_data", nargs=-1, type=click.Path())
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="Model file to write (.pt).")
@click.option("--epochs", type=click.IntRange(min=1), default=None, help="Maximum epochs (default: the model's).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the weights, the split and the sampling.")
@click.option("--batch-size", type=click.IntRange(min=1), default=None, help="Training batch size (default: the model's).")
@click.option("--samples-per-epoch", type=click.IntRange(min=1), default=None,
              help="Training samples drawn per epoch (default: all).")
@click.option("--side-cameras/--no-side-cameras", default=True, show_default=True,
              help="Also train on the left/right cameras with a steering correction.")
@click.option("--correction", type=float, default=0.2, show_default=True, help="Side-camera steering correction.")
@click.option("--sequence-length", type=click.IntRange(min=1), default=None,
              help="Chauffeur only: frames the LSTM sees (default 10).")
@click.option("--balance/--no-balance", default=True, show_default=True,
              help="Oversample rare steering values (weights 1/sqrt(bin count)).")
@click.option("--patience", type=click.IntRange(min=1), default=3, show_default=True, help="Early-stopping patience.")
@click.option("--threads", type=click.IntRange(min=1), default=None, help="PyTorch CPU threads.")
@exits_cleanly
def train(name, data, more_data, out, epochs, seed, batch_size, samples_per_epoch, side_cameras, correction,
          sequence_length, balance, patience, threads) -> None:
    """Train a driving model on recordings (centre camera, optionally left/right) and write its weights."""
    from selforacle.sdc.training import DEFAULT_EPOCHS, TrainingConfig, train_and_save

    dirs = existing_folders((*data, *more_data))
    check_outputs({"--out": out}, recordings=dirs)
    if sequence_length is not None and name != "chauffeur":
        raise click.UsageError("--sequence-length applies to chauffeur only")
    cfg = TrainingConfig(epochs=epochs or DEFAULT_EPOCHS[name], seed=seed, patience=patience,
                         side_cameras=side_cameras, steering_correction=correction,
                         samples_per_epoch=samples_per_epoch, threads=threads, balance=balance,
                         progress=show_progress())
    if batch_size:
        cfg.batch_size = batch_size
    params = {"sequence_length": sequence_length} if sequence_length else {}
    summary = train_and_save(name, dirs, out, cfg, **params)
    click.echo(f"wrote {out}: {name}, {summary['epochs_run']} epochs, best validation MSE "
               f"{summary['best_val_loss']:.4f}, {summary['frames']} frames, training {summary['seconds']:.0f} s")


@sdc.command()
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Output folder (resumable).")
@click.option("--laps", type=click.IntRange(min=1), default=2, show_default=True, help="Laps per run.")
@click.option("--models", "--agent", "models", default=",".join(MODEL_NAMES), show_default=True,
              help="Comma-separated models: dave2, epoch, chauffeur, model, TorchScript or ONNX files, plugin "
                   "agents or module:factory specs.")
@click.option("--tracks", default="lake,jungle,mountain", show_default=True,
              help="Comma-separated tracks: lake, jungle, mountain or road:SEED (an unknown one is refused with "
                   "the valid ones).")
@click.option("--conditions", default="all", show_default=True,
              help="Comma-separated conditions: nominal, daynight, rain, snow, fog, daynight+rain, daynight+snow, "
                   "daynight+fog, speed, delay (as `sim run --condition`); or all for the paper's eight.")
@click.option("--directions", default="normal", show_default=True, help="Comma-separated: normal, reverse.")
@click.option("--max-seconds", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Cap on simulated seconds per run (smoke tests).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the simulator's randomness.")
@click.option("--threads", type=click.IntRange(min=1), default=1, show_default=True, help="PyTorch CPU threads.")
@runtime_option()
@exits_cleanly
def grid(out, laps, models, tracks, conditions, directions, max_seconds, seed, threads, model_runtime) -> None:
    """Drive every model on every track under each condition; write grid.csv/grid.md and the recordings."""
    import torch

    from selforacle.sim.conditions import CONDITIONS
    from selforacle.study.grid import plan, run_grid

    def split(text: str) -> list[str]:
        return [p.strip() for p in text.split(",") if p.strip()]

    check_outputs({}, inputs={f"--models {m}": m for m in split(models)}, folders={"--out": out})
    torch.set_num_threads(threads)

    runs = plan(split(models), split(tracks), list(CONDITIONS) if conditions == "all" else split(conditions),
                split(directions))
    table = run_grid(out, runs, laps=laps, max_seconds=max_seconds, seed=seed, runtime=model_runtime)
    click.echo(f"{len(table)}/{len(runs)} runs finished, {int(table['misbehaviours'].sum()) if len(table) else 0} "
               f"misbehaviours; table in {Path(out) / 'grid.md'}")


@sdc.command()
@click.argument("spec")
@exits_cleanly
def info(spec) -> None:
    """Show what a model file (or a default model name) says about itself: params and training summary."""
    from selforacle.sdc.models import MODELS
    from selforacle.sdc.weights import default_weights_path, read_model_file

    path = default_weights_path(spec) if spec in MODELS else Path(spec)
    payload = read_model_file(path)
    meta = {k: v for k, v in payload.items() if k != "state_dict"}
    meta["file"] = str(path)
    meta["file_bytes"] = path.stat().st_size
    click.echo(json.dumps(meta, indent=2, default=str))
