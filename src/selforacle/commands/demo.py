"""`selforacle demo`: the README's main command."""

from __future__ import annotations

import click

from selforacle.commands import exits_cleanly, given_command
from selforacle.outputs import check_outputs


@click.command()
@click.option("--out", default="demo-out", show_default=True, type=click.Path(file_okay=False),
              help="Folder for the demo's outputs (rerun to resume).")
@click.option("--workers", type=click.IntRange(min=1), default=2, show_default=True,
              help="Local worker processes for the simulations.")
@click.option("--monitor-only", is_flag=True,
              help="Only the monitor demo on synthetic frames (under a minute): an SAE watching night fall.")
@exits_cleanly
def demo(out: str, workers: int, monitor_only: bool) -> None:
    """Run the quick study end to end (simulator, driving models, monitors, evaluation) and print the report."""
    check_outputs({}, folders={"--out": out})
    if monitor_only:
        from selforacle.monitor_demo import run_monitor_demo

        result = run_monitor_demo(out)
        click.echo(f"threshold theta = {result['theta']:.5f}; night starts falling at frame "
                   f"{result['condition_starts']}, first alarm at frame {result['first_alarm_frame']}, "
                   f"{result['alarm_episodes']} alarm episode(s); alarms on {result['nominal_alarm_rate']:.1%} of "
                   "nominal frames")
        click.echo(f"monitor: {result['monitor']}")
        click.echo(f"plot: {result['plot']}")
        return
    from pathlib import Path

    from selforacle.study import StudyConfig, run_study

    report = run_study(StudyConfig.quick_config(Path(out), workers=workers),
                       command=given_command(click.get_current_context()))
    click.echo(f"report: {report}")
