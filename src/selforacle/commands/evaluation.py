"""`selforacle evaluate` (and, appended later, `study`): argument parsing only.

The work happens in `selforacle.evaluation`; each command here is one click command object at module level
(the names `selforacle.cli` loads from here: `evaluate`, `study`), decorated with `exits_cleanly` so bad input is one
line on stderr and exit status 2. Heavy imports stay inside the command bodies.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import click

from selforacle.commands import (
    exits_cleanly,
    given_command,
    handover_options,
    json_destination,
    json_or_file_option,
    runtime_option,
)
from selforacle.monitors.registry import kinds, study_kinds
from selforacle.outputs import check_outputs

log = logging.getLogger(__name__)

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
              help="Alarm threshold theta on the filtered score (a window alarms when its score reaches theta).")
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
@click.option("--out", "out", type=click.Path(dir_okay=False), default=None, help="Metrics JSON file to write.")
@json_or_file_option("the metrics")
@click.option("--windows", "windows_out", type=click.Path(dir_okay=False), default=None,
              help="Also write every window (run, kind, frames, score, alarm, counted as) to this CSV.")
@click.option("--protocol", type=click.Choice(["strict", "paper", "nominal"]), default="strict", show_default=True,
              help="Which protocol the metrics follow: strict (all windows), paper (the 2020 scripts' sweep and "
                   "suppression), nominal (negatives from the --nominal runs); see docs/evaluation.md.")
@click.option("--nominal", "nominal_csv", type=click.Path(dir_okay=False), default=None,
              help="SCORES.csv of the same model's nominal runs: enables the nominal protocol.")
@exits_cleanly
def evaluate(scores_csv, threshold, epsilon, monitor_file, window, reaction, healing, filter_k, out, json_arg,
             windows_out, protocol, nominal_csv) -> None:
    """Label SCORES.csv (run, frame, misbehaviour, loss) into windows and compute TP/FP/TN/FN, rates and AUCs.

    The metrics go to --out FILE and/or, with --json, to stdout.
    """
    from selforacle.evaluation.labelling import label_scores
    from selforacle.evaluation.metrics import annotate
    from selforacle.evaluation.protocols import (
        PROTOCOLS,
        protocol_aucs,
        protocol_metrics,
        protocol_previous,
        protocol_table,
    )
    from selforacle.evaluation.scores_io import read_scores
    from selforacle.fileio import atomic_write_csv, atomic_write_json, json_text

    if protocol == "nominal" and nominal_csv is None:
        raise click.UsageError("--protocol nominal needs --nominal SCORES.csv (the nominal runs)")
    json_out, json_name, print_json = json_destination(json_arg, out)
    if json_out is None and not print_json:
        raise click.UsageError("give --out FILE for the metrics (or --json to print them)")
    check_outputs({json_name: json_out, "--windows": windows_out},
                  inputs={"SCORES_CSV": scores_csv, "--monitor": monitor_file})
    theta, k = resolve_threshold(threshold, epsilon, monitor_file, filter_k)
    params = {"window": window, "reaction": reaction, "healing": healing, "filter_k": k}
    unexpected = label_scores(read_scores(scores_csv), **params)
    nominal = label_scores(read_scores(nominal_csv), **params) if nominal_csv is not None else None
    tables = {name: protocol_table(name, unexpected, nominal) for name in PROTOCOLS
              if name != "nominal" or nominal is not None}
    chosen = tables[protocol]
    metrics = protocol_metrics(protocol, chosen, theta)
    metrics["protocol"] = protocol
    metrics["protocols"] = {name: dict(zip(("auc_roc", "auc_prc"), protocol_aucs(name, tables[name]), strict=True))
                            if name in tables else None for name in PROTOCOLS}
    if windows_out is not None:
        windows = annotate(chosen, theta, protocol_previous(protocol, chosen))
        table = windows.assign(alarm=windows["alarm"].astype(int))[list(WINDOW_CSV_COLUMNS)]
        atomic_write_csv(windows_out, table)
    if json_out is not None:
        atomic_write_json(json_out, metrics)
    say = log.info if print_json else click.echo  # with --json, stdout holds the JSON alone
    if print_json:
        click.echo(json_text(metrics))
    rate = ", ".join(f"{key}={_fmt(metrics[key])}" for key in ("tpr", "fpr", "f1", "auc_roc", "auc_prc"))
    say(f"{protocol} protocol, theta={theta:.6g} k={k}: {metrics['anomalous_windows']} anomalous / "
        f"{metrics['normal_windows']} normal windows; TP={metrics['tp']} FP={metrics['fp']} TN={metrics['tn']} "
        f"FN={metrics['fn']}; {rate}" + (f"; wrote {json_out}" if json_out is not None else ""))
    if nominal is None:
        say("nominal protocol unavailable: give --nominal SCORES.csv with the nominal runs")


def _fmt(value: float | None) -> str:
    return "null" if value is None else f"{value:.4g}"


@click.command()
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Study folder (created; reused to resume).")
@click.option("--models", "--agent", "models", default="dave2,epoch,chauffeur", show_default=True,
              help="Driving models, comma-separated: dave2, epoch, chauffeur, model/TorchScript/ONNX files, "
                   "plugin agents or module:factory.")
@click.option("--tracks", default=None,
              help="Training tracks: lake, jungle, mountain, road:SEED or road:FIRST-LAST, comma-separated "
                   "(default lake,jungle,mountain; --quick: lake).")
@click.option("--test-tracks", default=None,
              help="Fresh roads (same forms as --tracks), driven and scored like the training tracks but never "
                   "fitted on; reported apart. A folder keeps the set it was started with.")
@click.option("--forecaster-data", "forecaster_data", multiple=True,
              type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="Another study folder (repeatable) whose training-track runs of these driving models the "
                   "forecaster also learns from and calibrates on, read only and never scored here; a fold skips "
                   "their runs of the tracks it scores.")
@click.option("--conditions", default=None,
              help="Conditions, comma-separated: nominal, daynight, rain, snow, fog, daynight+rain, daynight+snow, "
                   "daynight+fog (the paper's eight, the default) and the stressors speed, delay.")
@click.option("--stressors", default=None,
              help="Stressors whose runs are added to the grid, comma-separated: speed, delay (the image stays "
                   "nominal).")
@click.option("--monitors", default=None,
              help=f"Monitor kinds, comma-separated: the registry's {', '.join(kinds())} (plugins included: "
                   "`selforacle monitor kinds`); the trends sae-trend, dae-trend, cae-trend, vae-trend, lstm-trend, "
                   "mcdropout-trend, ensemble-trend, attention-trend, attention-derivative-trend; combo (default: "
                   f"{','.join(study_kinds())}, the study's default trends and their combo; --quick leaves out the "
                   "white-box kinds).")
@click.option("--vgg-weights", type=click.Path(exists=True, dir_okay=False), default=None,
              help="torchvision VGG19 ImageNet state dict for DeepRoad.")
@click.option("--deeproad-standin", type=click.Choice(["random-vgg19"]), default=None,
              help="Run DeepRoad with a documented stand-in in place of --vgg-weights, labelled as such (random-vgg19: "
                   "a seeded random VGG19).")
@click.option("--laps", type=click.IntRange(min=1), default=None, help="Laps per simulation (default 2; --quick: 1).")
@click.option("--workers", type=click.IntRange(min=1), default=2, show_default=True,
              help="Local worker processes for the simulations and the evaluation's bootstrap intervals.")
@click.option("--executor", type=click.Choice(["local", "ray"]), default="local", show_default=True,
              help="Run collection and simulation jobs on local worker processes or a Ray cluster.")
@click.option("--address", default=None,
              help="Ray cluster address for --executor ray ('auto', 'ray://HOST:10001'; default: a local Ray).")
@click.option("--quick", is_flag=True, help="Reduced study (one track, short runs, small monitors): minutes.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the simulations and the training.")
@runtime_option("--runtime", "auto", "the driving models and the monitors' batched scoring run")
@click.option("--healing", "healing_action", type=click.Choice(["slow", "stop", "handover"]), default=None,
              help="Closed loop: drive every run again with the oracle and this healing policy in the loop "
                   "(may run as a second invocation on a finished study folder).")
@handover_options("expert", "--healing handover: the agent that takes over (any --agent spec of sim run; "
                  "expert, the simulator's driver, stands in for a human safety driver)")
@click.option("--healing-monitors", default=None,
              help="Monitor kinds for the closed loop, comma-separated: any that --monitors takes, or the two "
                   "reference oracles foresight and condition (default: the best two by AUC-PRC, plus DeepRoad if "
                   "present).")
@click.option("--healing-epsilons", default="0.05", show_default=True,
              help="Comma-separated epsilons of the closed-loop oracle (each one drives every run again).")
@click.option("--healing-models", default=None,
              help="Driving models whose runs the closed loop drives again, comma-separated, among the study's "
                   "--models (default: every model of the study).")
@exits_cleanly
def study(out, models, tracks, test_tracks, forecaster_data, conditions, stressors, monitors, vgg_weights, deeproad_standin, laps, workers,
          executor, address, quick, seed, runtime, healing_action, fallback, takeover_s, healing_monitors,
          healing_epsilons, healing_models) -> None:
    """The whole study: data, driving models, monitors, 72 simulations, scoring, evaluation, report (resumable)."""
    from selforacle.sdc.plugins import parse_agent_list
    from selforacle.sim.conditions import ALL_CONDITIONS, STRESSORS
    from selforacle.sim.tracks import parse_tracks
    from selforacle.study import StudyConfig, parse_list, run_study, study_choices

    options = {"models": parse_agent_list(models),
               "monitors": parse_list(monitors, study_choices(), "monitor kind"),
               "workers": workers, "executor": executor, "address": address, "vgg_weights": vgg_weights, "deeproad_standin": deeproad_standin, "seed": seed,
               "runtime": runtime}
    if tracks:
        options["tracks"] = parse_tracks(tracks)
    if test_tracks:
        options["test_tracks"] = parse_tracks(test_tracks)
    if forecaster_data:
        options["forecaster_data"] = tuple(forecaster_data)
    if conditions:
        options["conditions"] = parse_list(conditions, ALL_CONDITIONS, "condition")
    if stressors:
        options["stressors"] = parse_list(stressors, STRESSORS, "stressor")
    if laps:
        options["laps"] = laps
    for given, name in ((healing_monitors, "--healing-monitors"), (healing_models, "--healing-models")):
        if given and not healing_action:
            raise click.UsageError(f"{name} needs --healing slow, stop or handover")
    if healing_action:
        from selforacle.study.online import REFERENCES

        options["closed_loop"] = healing_action
        options["closed_loop_monitors"] = parse_list(healing_monitors, (*study_choices(), *REFERENCES),
                                                     "monitor kind")
        options["closed_loop_fallback"] = check_fallback(fallback) if healing_action == "handover" else "expert"
        options["closed_loop_takeover_s"] = takeover_s
        options["closed_loop_epsilons"] = parse_epsilons(healing_epsilons)
        if healing_models:
            study_models = options["models"] or StudyConfig.__dataclass_fields__["models"].default
            options["closed_loop_models"] = parse_list(healing_models, study_models, "driving model")
    check_outputs({}, inputs={"--vgg-weights": vgg_weights}, folders={"--out": out})
    config = StudyConfig.quick_config(out, **options) if quick else StudyConfig(out=Path(out), **options)
    report = run_study(config, command=given_command(click.get_current_context()))
    click.echo(f"report: {report}")


def check_fallback(spec: str) -> str:
    """`spec` if it names an agent that `sim run --agent` takes (a driving model is loaded once to check it)."""
    from pathlib import Path

    from selforacle.sdc.models import MODELS

    if spec == "expert" or spec.startswith("constant:") or spec in MODELS or Path(spec).is_file():
        return spec
    from selforacle.sdc.agent import load_agent

    load_agent(spec)  # raises the clear error of an unknown agent
    return spec


def parse_epsilons(text: str) -> tuple[float, ...]:
    """'0.05,0.01' -> (0.05, 0.01), each in (0, 1); a bad value is a usage error."""
    values = []
    for item in (v.strip() for v in text.split(",") if v.strip()):
        try:
            eps = float(item)
        except ValueError:
            raise click.BadParameter(f"{item!r} is not a number", param_hint="--healing-epsilons") from None
        if not 0 < eps < 1:
            raise click.BadParameter(f"{item} is not in (0, 1)", param_hint="--healing-epsilons")
        values.append(eps)
    if not values:
        raise click.BadParameter("give at least one epsilon", param_hint="--healing-epsilons")
    return tuple(dict.fromkeys(values))
