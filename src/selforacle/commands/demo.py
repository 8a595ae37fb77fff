"""`selforacle demo`: the README's main command."""

from __future__ import annotations

import click

from selforacle.commands import exits_cleanly


@click.command()
@click.option("--out", default="demo-out", show_default=True, type=click.Path(file_okay=False),
              help="Folder for the demo's outputs.")
@exits_cleanly
def demo(out: str) -> None:
    """Train a monitor on synthetic nominal frames and watch it raise an alarm as night falls."""
    from selforacle.demo import run_monitor_demo

    result = run_monitor_demo(out)
    click.echo(f"threshold theta = {result['theta']:.5f}; condition starts at frame {result['condition_starts']}, "
               f"first alarm at frame {result['first_alarm_frame']}, {result['alarm_episodes']} alarm episode(s); "
               f"alarms on {result['nominal_alarm_rate']:.1%} of nominal frames")
    click.echo(f"monitor: {result['monitor']}")
    click.echo(f"plot: {result['plot']}")
