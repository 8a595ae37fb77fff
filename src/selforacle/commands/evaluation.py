"""`selforacle evaluate` (and, appended later, `study`): argument parsing only.

The work happens in `selforacle.evaluation`; each command here is one click command object at module level
(the names `selforacle.cli` loads from here: `evaluate`, `study`), decorated with `exits_cleanly` so bad input is one
line on stderr and exit status 2. Heavy imports stay inside the command bodies.
"""

from __future__ import annotations

import math

import click

from selforacle.commands import exits_cleanly

#: Columns of the `--windows` CSV, in order.
WINDOW_CSV_COLUMNS: tuple[str, ...] = (
    "run", "kind", "first_frame", "last_frame", "first_pos", "last_pos", "score", "alarm", "counted_as",
)


def resolve_threshold(
    threshold: float | None, epsilon: float | None, monitor_file: str | None, filter_k: int | None
) -> tuple[float, int]:
    """(theta, filter k) from --threshold, or --epsilon with --monitor; k defaults to the monitor's, else 1."""
    if (threshold is None) == (epsilon is None):
        raise click.UsageError("give exactly one of --threshold THETA or --epsilon E (with --monitor FILE)")
    if epsilon is not None and monitor_file is None:
        raise click.UsageError("--epsilon needs --monitor FILE (theta comes from the monitor's gamma fit)")
    if threshold is not None and math.isnan(threshold):
        raise click.UsageError("--threshold must be a number, got nan")
    monitor = None
    if monitor_file is not None:
        from selforacle.monitors import load_monitor

        monitor = load_monitor(monitor_file)
    theta = float(threshold) if threshold is not None else float(monitor.threshold(epsilon))
    k = filter_k if filter_k is not None else (int(monitor.filter_k_) if monitor is not None else 1)
    return theta, k


@click.command()
@click.argument("scores_csv", type=click.Path(dir_okay=False))
@click.option("--threshold", "threshold", type=float, default=None,
              help="Alarm threshold theta on the filtered score (a window alarms when its score >= theta).")
@click.option("--epsilon", type=click.FloatRange(0.0, 1.0, min_open=True, max_open=True), default=None,
              help="False-alarm rate: theta from --monitor's gamma fit, in place of --threshold.")
@click.option("--monitor", "monitor_file", type=click.Path(dir_okay=False), default=None,
              help="Monitor file: gives theta with --epsilon and the default --filter-k.")
@click.option("--window", type=click.IntRange(min=1), default=30, show_default=True,
              help="Frames per anomalous and normal window (a).")
@click.option("--reaction", type=click.IntRange(min=0), default=50, show_default=True,
              help="Reaction period in frames (r) between an anomalous window and its misbehaviour.")
@click.option("--healing", type=click.IntRange(min=0), default=60, show_default=True,
              help="Healing period in frames (h) after a misbehaviour, never labelled.")
@click.option("--filter-k", type=click.IntRange(min=1), default=None,
              help="Moving-average length of the filtered score (default: the monitor's, else 1).")
@click.option("--json", "json_out", required=True, type=click.Path(dir_okay=False), help="Metrics JSON to write.")
@click.option("--windows", "windows_out", type=click.Path(dir_okay=False), default=None,
              help="Also write every window (run, kind, frames, score, alarm, counted as) to this CSV.")
@exits_cleanly
def evaluate(scores_csv, threshold, epsilon, monitor_file, window, reaction, healing, filter_k, json_out,
             windows_out) -> None:
    """Label SCORES.csv (run, frame, misbehaviour, loss) into windows and compute TP/FP/TN/FN, rates and AUCs."""
    from selforacle.evaluation.metrics import evaluate_scores
    from selforacle.evaluation.scores_io import read_scores
    from selforacle.fileio import atomic_write_csv, atomic_write_json

    theta, k = resolve_threshold(threshold, epsilon, monitor_file, filter_k)
    scores = read_scores(scores_csv)
    metrics, windows = evaluate_scores(scores, theta, window=window, reaction=reaction, healing=healing,
                                       filter_k=k)
    if windows_out is not None:
        table = windows.assign(alarm=windows["alarm"].astype(int))[list(WINDOW_CSV_COLUMNS)]
        atomic_write_csv(windows_out, table)
    atomic_write_json(json_out, metrics)
    rate = ", ".join(f"{key}={_fmt(metrics[key])}" for key in ("tpr", "fpr", "f1", "auc_roc", "auc_prc"))
    click.echo(f"theta={theta:.6g} k={k}: {metrics['anomalous_windows']} anomalous / {metrics['normal_windows']} "
               f"normal windows; TP={metrics['tp']} FP={metrics['fp']} TN={metrics['tn']} FN={metrics['fn']}; "
               f"{rate}; wrote {json_out}")


def _fmt(value: float | None) -> str:
    return "null" if value is None else f"{value:.4g}"


# --- placeholder ----------------------------------------------------------------------------------------------
# `selforacle.cli` loads `study` from this module; without that object `selforacle --help` fails with an
# AttributeError. Replace the placeholder by the real command of the same name (issue 5, deliverable 3).


def _not_yet(name: str) -> click.Command:
    @click.command(name=name, hidden=True, context_settings={"ignore_unknown_options": True})
    @click.argument("args", nargs=-1, type=click.UNPROCESSED)
    def placeholder(args: tuple[str, ...]) -> None:
        click.echo(f"error: `selforacle {name}` is not implemented yet (issue 5)", err=True)
        raise SystemExit(2)

    placeholder.help = f"Not implemented yet: `selforacle {name}` (issue 5)."
    return placeholder


study = _not_yet("study")
