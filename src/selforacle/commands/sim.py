"""`selforacle sim`: collect training data, run an agent, preview conditions (argument parsing only)."""

from __future__ import annotations

import json

import click

from selforacle.commands import (
    HEALING_CHOICES,
    conditions,
    exits_cleanly,
    handover_options,
    runtime_option,
    tracks,
)
from selforacle.logs import show_progress
from selforacle.outputs import check_outputs

TRACK_HELP = "Track to drive."
CONDITION_HELP = ("Weather and light (nominal, one effect, or daynight+ an effect), or a stressor that leaves the "
                  "image nominal (speed, delay); the intensity cycles over time.")
SEED_HELP = "Seed of the simulator's randomness (weather particles, expert noise)."


@click.group()
def sim() -> None:
    """The embedded driving simulator: training data, autonomous runs, condition previews."""


@sim.command()
@click.option("--track", required=True, type=tracks(), help=TRACK_HELP)
@click.option("--laps", type=click.IntRange(min=1), default=10, show_default=True, help="Laps per direction.")
@click.option("--direction", type=click.Choice(["normal", "reverse", "both"]), default="normal", show_default=True,
              help="Driving direction ('both': the laps once each way).")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="recording folder to write")
@click.option("--seed", type=int, default=0, show_default=True, help=SEED_HELP)
@click.option("--quiet", is_flag=True, help="No progress bar (as the global `selforacle -q`).")
@exits_cleanly
def collect(track: str, laps: int, direction: str, out: str, seed: int, quiet: bool) -> None:
    """Training mode: the expert drives LAPS nominal laps; all three cameras are recorded."""
    check_outputs({}, folders={"--out": out})
    from selforacle.sim.runner import collect as collect_laps

    for s in collect_laps(track, laps, out, direction=direction, seed=seed, progress=not quiet and show_progress()):
        click.echo(f"{s.track}/{s.direction}: {s.frames} frames, {s.laps} laps, {s.obes} OBEs, "
                   f"{s.crashes} crashes, {s.wall_seconds:.0f} s")
    click.echo(f"recording written to {out}")


@sim.command()
@click.option("--track", required=True, type=tracks(), help=TRACK_HELP)
@click.option("--condition", type=conditions(), default="nominal", show_default=True, help=CONDITION_HELP)
@click.option("--laps", type=click.IntRange(min=1), default=2, show_default=True, help="Laps to drive.")
@click.option("--agent", required=True,
              help="expert, constant:STEERING, a driving model (dave2, epoch, chauffeur or a file from sdc train), a "
                   "TorchScript or ONNX file, a plugin agent or module:factory")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="recording folder to write")
@click.option("--direction", type=click.Choice(["normal", "reverse"]), default="normal", show_default=True,
              help="Driving direction.")
@click.option("--speed-limit", type=click.FloatRange(min=1.0, max=30.0), default=30.0, show_default=True,
              help="mph")
@click.option("--monitor", "monitor", type=click.Path(dir_okay=False), default=None,
              help="fitted monitor file to attach as a live online oracle")
@click.option("--epsilon", type=click.FloatRange(min=0.0, max=1.0, min_open=True, max_open=True), default=0.05,
              show_default=True, help="false-alarm rate of the oracle's threshold")
@click.option("--healing", type=click.Choice(HEALING_CHOICES), default="none", show_default=True,
              help="Self-healing action while the oracle's alarm episode lasts (needs --monitor).")
@handover_options("expert", "handover: the agent that drives once the takeover time has passed (any --agent "
                  "spec; expert, the simulator's driver, stands in for a human safety driver)")
@click.option("--oracle-runtime", type=click.Choice(["torch", "onnx"]), default="torch", show_default=True,
              help="Per-frame scoring of --monitor on torch or onnxruntime (faster on one core; SAE/DAE/CAE/VAE).")
@runtime_option()
@click.option("--max-seconds", type=click.FloatRange(min=0.0, min_open=True), default=None,
              help="end after this many simulated seconds even if the laps are not done")
@click.option("--seed", type=int, default=0, show_default=True, help=SEED_HELP)
@click.option("--cameras", default="center", show_default=True, help="comma-separated: center,left,right")
@click.option("--json", "as_json", is_flag=True, help="print the summary as JSON")
@click.option("--quiet", is_flag=True, help="No progress bar (as the global `selforacle -q`).")
@exits_cleanly
def run(track: str, condition: str, laps: int, agent: str, out: str, direction: str, speed_limit: float,
        monitor: str | None, epsilon: float, healing: str, fallback: str, takeover_s: float, oracle_runtime: str,
        model_runtime: str, max_seconds: float | None, seed: int, cameras: str, as_json: bool, quiet: bool) -> None:
    """Autonomous mode: AGENT drives LAPS laps under CONDITION, every frame recorded."""
    if healing != "none" and monitor is None:
        raise click.UsageError("--healing needs --monitor")
    check_outputs({}, inputs={"--monitor": monitor, "--agent": agent,
                              **({"--fallback": fallback} if healing == "handover" else {})},
                  folders={"--out": out})
    oracle = None
    if monitor is not None:
        from selforacle.monitors import load_monitor
        from selforacle.oracle import OnlineOracle

        # what watches this run: a forecaster with the route map drives this run's route
        watcher = load_monitor(monitor).for_run(str(agent), track, direction)
        oracle = OnlineOracle(watcher, epsilon=epsilon, runtime=oracle_runtime)
    from selforacle.sim.runner import run_simulation

    cams = tuple(c.strip() for c in cameras.split(",") if c.strip())
    summary = run_simulation(track, condition, laps, agent, out, direction=direction, speed_limit=speed_limit,
                             oracle=oracle, healing=healing, max_seconds=max_seconds, seed=seed, cameras=cams,
                             progress=not quiet and show_progress(), model_runtime=model_runtime,
                             fallback=fallback if healing == "handover" else None, takeover_s=takeover_s)
    if as_json:
        click.echo(json.dumps(summary.to_dict(), default=str))
    else:
        click.echo(f"{summary.track}/{summary.condition}/{summary.direction}: {summary.frames} frames, "
                   f"{summary.laps} laps, {summary.obes} OBEs, {summary.crashes} crashes, "
                   f"{summary.alarms} alarm frames, {summary.wall_seconds:.0f} s wall; recording in {out}")


@sim.command()
@click.option("--track", required=True, type=tracks(), help=TRACK_HELP)
@click.option("--condition", type=conditions(), default="nominal", show_default=True, help=CONDITION_HELP)
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False), help="PNG file to write")
@click.option("--direction", type=click.Choice(["normal", "reverse"]), default="normal", show_default=True,
              help="Driving direction.")
@click.option("--period", type=click.FloatRange(min=1.0), default=60.0, show_default=True,
              help="intensity cycle length [s]")
@click.option("--seed", type=int, default=0, show_default=True, help=SEED_HELP)
@exits_cleanly
def preview(track: str, condition: str, out: str, direction: str, period: float, seed: int) -> None:
    """Write a contact sheet of 8 frames across one intensity cycle."""
    check_outputs({"--out": out})
    from selforacle.sim.preview import write_preview

    path = write_preview(track, condition, out, direction=direction, period_s=period, seed=seed, scale=0.75)
    click.echo(f"preview written to {path}")


@sim.command()
@click.option("--url", default="http://127.0.0.1:4567", show_default=True, help="drive server (selforacle drive)")
@click.option("--track", required=True, type=tracks(), help=TRACK_HELP)
@click.option("--condition", type=conditions(), default="nominal", show_default=True, help=CONDITION_HELP)
@click.option("--laps", type=click.IntRange(min=1), default=1, show_default=True, help="Laps to drive.")
@click.option("--direction", type=click.Choice(["normal", "reverse"]), default="normal", show_default=True,
              help="Driving direction.")
@click.option("--max-seconds", type=click.FloatRange(min=0.0, min_open=True), default=None,
              help="end after this many simulated seconds even if the laps are not done")
@click.option("--seed", type=int, default=0, show_default=True, help=SEED_HELP)
@click.option("--json", "as_json", is_flag=True, help="print the summary as JSON")
@exits_cleanly
def connect(url: str, track: str, condition: str, laps: int, direction: str, max_seconds: float | None, seed: int,
            as_json: bool) -> None:
    """Act as the Udacity simulator: drive LAPS laps with the commands of the drive server at URL."""
    from selforacle.bridge.client import connect_dict, drive_simulator

    s = drive_simulator(url, track, condition, laps, direction=direction, seed=seed, max_seconds=max_seconds)
    click.echo(json.dumps(connect_dict(s), default=str) if as_json else
               f"{s.track}/{s.condition}/{s.direction}: {s.frames} frames, {s.laps} laps, {s.obes} OBEs, "
               f"{s.crashes} crashes, {s.alarms} alarm frames; round trip "
               f"{s.extra['rtt_ms'].get('median', float('nan')):.1f} ms median")
