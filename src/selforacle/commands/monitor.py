"""`selforacle monitor train|score|info|export` and `selforacle threshold`: argument parsing only."""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import click

from selforacle.commands import exits_cleanly, json_destination, json_or_file_option, monitor_kinds
from selforacle.errors import DataError
from selforacle.logs import show_progress
from selforacle.outputs import check_outputs, existing_folders
from selforacle.threshold import THRESHOLD_METHODS

log = logging.getLogger(__name__)
EPSILON = click.FloatRange(0.0, 1.0, min_open=True, max_open=True)


DATA_HELP = "Recording folder(s); several may follow one --data, or repeat --data."


#: Each kind's own option of `monitor train` and the constructor parameters it sets: an option applies to a kind
#: whose class takes one of them (read from the class's signature, so a plugin kind gets the options it takes).
KIND_OPTIONS: dict[str, tuple[str, ...]] = {
    "--score": ("scoring", "map_score"), "--tails": ("tails",),
    "--vgg-weights": ("vgg_weights",), "--deeproad-standin": ("standin",), "--deeproad-input": ("input_size",),
    "--pca-frames": ("pca_frames",), "--score-stride": ("score_stride",), "--driving-model": ("driving_model",),
    "--passes": ("passes",), "--mc-scope": ("scope",), "--members": ("members",),
    "--member-epochs": ("member_epochs",), "--smoothgrad-samples": ("smoothgrad_samples",),
    "--inputs": ("inputs",), "--learner": ("learner",), "--route-map": ("sources",), "--labelling": ("window",),
}


def kind_options(kind: str) -> list[str]:
    """The options of `KIND_OPTIONS` that apply to `kind` (its class takes what they set)."""
    from selforacle.monitors import spec

    takes = set(spec(kind).load()._param_names())
    return [option for option, params in KIND_OPTIONS.items() if takes & set(params)]


def check_kind_options(kind: str, given: dict[str, object]) -> None:
    """DataError (exit 2) naming the options given that do not apply to `kind`, and the ones that do."""
    own = kind_options(kind)
    foreign = [option for option, value in given.items() if value is not None and option not in own]
    if foreign:
        raise DataError(f"{', '.join(foreign)} {'does' if len(foreign) == 1 else 'do'} not apply to --kind {kind} "
                        f"(its own options: {', '.join(own) or 'none'})")


class KindOptionsCommand(click.Command):
    """`monitor train`: its --help ends with each registered kind's own options (read when help is shown)."""

    def format_epilog(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        from selforacle.monitors import kinds

        with formatter.section("Each kind's own options (the others above apply to every kind)"):
            formatter.write_dl([(kind, ", ".join(kind_options(kind)) or "none") for kind in kinds()])
        super().format_epilog(ctx, formatter)


@click.group()
def monitor() -> None:
    """Train monitors on nominal recordings, score recordings, inspect monitor files."""


@monitor.command(cls=KindOptionsCommand)
@click.option("--kind", required=True, type=monitor_kinds(),
              help="Monitor kind, from the registry (plugins included; `selforacle monitor kinds` lists them).")
@click.option("--data", "data", required=True, multiple=True, help=DATA_HELP + " Nominal driving.")
@click.argument("more_data", nargs=-1, type=click.Path())
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="Monitor file to write.")
@click.option("--epochs", type=click.IntRange(min=1), default=None, help="Training epochs (default: the kind's).")
@click.option("--samples-per-epoch", type=click.IntRange(min=1), default=None,
              help="Training items drawn per epoch (default: all), to bound training time on large data.")
@click.option("--batch-size", type=click.IntRange(min=1), default=None, help="Training batch size (default: the kind's).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the training and the calibration split.")
@click.option("--calibration-split", type=click.FloatRange(0.0, 1.0, max_open=True), default=0.2, show_default=True,
              help="Held-out fraction of each recording the gamma is fitted on; 0 = fit on training errors (paper).")
@click.option("--calibration-blocks", type=click.IntRange(min=1), default=None,
              help="Spread the calibration split over N equal segments of each recording (the split fraction of "
                   "each), so that it sees the whole lap (default: the kind's; 1 = the recording's end).")
@click.option("--filter-k", type=click.IntRange(min=1), default=None,
              help="Moving-average length (default: chosen from the calibration errors).")
@click.option("--score", "score_option", default=None,
              help="What is scored. Reconstructors: measures joined by '+': mse (default), ssim, gradient, vgradient, "
                   "hgradient, anisotropy, blockiness (the JPEG block grid), intensity (mean brightness), "
                   "mahalanobis (e.g. mse+mahalanobis). attention: mean (default) or derivative (the mean change "
                   "between consecutive maps). Checked against the kind's allowed values.")
@click.option("--tails", type=click.Choice(["upper", "both"]), default=None,
              help="Reconstructors: 'both' tests both tails of each measure (epsilon/2 each); default upper.")
@click.option("--side-cameras/--no-side-cameras", default=False, show_default=True,
              help="Add left/right camera frames to the training frames (as the paper's autoencoders did).")
@click.option("--skip-bad", is_flag=True, help="Skip missing or corrupt images (counted and reported).")
@click.option("--vgg-weights", type=click.Path(exists=True, dir_okay=False), default=None,
              help="DeepRoad only: torchvision VGG19 ImageNet state dict.")
@click.option("--deeproad-standin", type=click.Choice(["random-vgg19"]), default=None,
              help="DeepRoad only: a documented stand-in feature extractor in place of --vgg-weights, labelled as "
                   "such (random-vgg19: a seeded random VGG19).")
@click.option("--deeproad-input", default=None,
              help="DeepRoad only: VGG19 input, '224' (the paper's re-implementation, default) or '120x90'.")
@click.option("--score-stride", type=click.IntRange(min=1), default=None,
              help="DeepRoad and white-box kinds: score every N-th frame (the others are left unscored).")
@click.option("--pca-frames", type=click.IntRange(min=10), default=None,
              help="DeepRoad only: training frames sampled for the PCA and the k-NN reference (default 3000).")
@click.option("--threshold-method", type=click.Choice(list(THRESHOLD_METHODS)), default=None,
              help="Thresholds from the gamma fit, the conformal quantile, or the highest of each calibration run's "
                   "conformal quantile (default: gamma; conformal for trends; conformal-per-run for the forecaster).")
@click.option("--filter", "filter_", type=click.Choice(["mean", "trend"]), default="mean", show_default=True,
              help="Score the error itself (then its causal mean) or its trend (its rise over --trend-horizon).")
@click.option("--trend-horizon", type=click.IntRange(min=1), default=60, show_default=True,
              help="Trend: frames between the two 10-value means compared.")
@click.option("--driving-model", default=None,
              help="White-box kinds: dave2, epoch, chauffeur (shipped weights) or a driving-model file.")
@click.option("--passes", type=click.IntRange(min=2), default=None, help="mcdropout: stochastic passes (default 32).")
@click.option("--mc-scope", type=click.Choice(["all", "last"]), default=None,
              help="mcdropout: sample every dropout layer (default) or only the last.")
@click.option("--members", type=click.IntRange(min=2), default=None, help="ensemble: members (default 5).")
@click.option("--member-epochs", type=click.IntRange(min=1), default=None, help="ensemble: epochs per member (default 3).")
@click.option("--smoothgrad-samples", type=click.IntRange(min=1), default=None,
              help="attention: noisy copies per SmoothGrad map (default 16).")
@click.option("--inputs", default=None,
              help="forecaster: other monitors' files whose values it also reads (comma-separated); the simulator's "
                   "privileged columns (condition, intensity, cte, ...) are refused.")
@click.option("--learner", type=click.Choice(["hgb", "fusion"]), default=None,
              help="forecaster: the late fusion of an image and a state model (fusion, default) or gradient "
                   "boosting over all features (hgb, default with --route-map).")
@click.option("--route-map/--no-route-map", "route_map", default=None,
              help="forecaster: also read the road's curvature ahead on the route map, placed by the car's own speed "
                   "from the route's start (each recording's run.json names its track and direction; online, "
                   "Forecaster.set_route). Default: off.")
@click.option("--labelling", default=None, metavar="WINDOW,REACTION,HEALING",
              help="forecaster: the labelling (frames) whose anomalous windows it learns to predict (default 30,50,60, "
                   "as `selforacle evaluate`).")
@exits_cleanly
def train(kind, data, more_data, out, epochs, samples_per_epoch, batch_size, seed, calibration_split,
          calibration_blocks, filter_k, score_option, tails, side_cameras, skip_bad, vgg_weights, deeproad_standin, deeproad_input, score_stride,
          pca_frames, threshold_method, filter_, trend_horizon, driving_model, passes, mc_scope, members, member_epochs,
          smoothgrad_samples, inputs, learner, route_map, labelling) -> None:
    """Train a monitor on nominal recordings and fit its threshold (the forecaster: on labelled runs of any
    condition, its threshold on the nominal ones)."""
    from selforacle.monitors import make, spec
    from selforacle.monitors.base import LABELLED_RUNS
    from selforacle.monitors.pipeline import load_training_frames

    check_kind_options(kind, {
        "--score": score_option, "--tails": tails, "--vgg-weights": vgg_weights, "--deeproad-standin": deeproad_standin,
        "--deeproad-input": deeproad_input, "--pca-frames": pca_frames, "--score-stride": score_stride,
        "--driving-model": driving_model, "--passes": passes, "--mc-scope": mc_scope, "--members": members,
        "--member-epochs": member_epochs, "--smoothgrad-samples": smoothgrad_samples, "--inputs": inputs,
        "--learner": learner, "--route-map": route_map, "--labelling": labelling})
    dirs = existing_folders((*data, *more_data))
    check_outputs({"--out": out}, inputs={"--vgg-weights": vgg_weights}, recordings=dirs)
    if spec(kind).load().trained_on == LABELLED_RUNS:  # the forecaster: labelled runs of any condition
        from selforacle.commands.forecaster import train_forecaster
        from selforacle.monitors.forecaster import default_learner

        sources = ("image", "telemetry", "route", "scores") if route_map else ("image", "telemetry", "scores")
        train_forecaster(dirs, out, driving_model=driving_model, seed=seed, threshold_method=threshold_method,
                         inputs=inputs, learner=learner or default_learner(sources), labelling=labelling,
                         sources=sources)
        return
    takes = set(spec(kind).load()._param_names())  # what the kind's class takes decides which options apply
    attention_score, scoring = (score_option, None) if "map_score" in takes else (None, score_option)
    if attention_score is not None and attention_score not in ("mean", "derivative"):
        raise DataError(f"--score for {kind} is mean or derivative, got {attention_score!r}")
    params = {"seed": seed, "calibration_split": calibration_split, "filter_k": filter_k, "filter": filter_,
              "trend_horizon": trend_horizon}
    # given only when asked for, so that a kind's own default (the registry's) stays in force otherwise
    params.update({k: v for k, v in {"threshold_method": threshold_method,
                                     "calibration_blocks": calibration_blocks}.items() if v is not None})
    params.update(_white_box_params(kind, takes, dirs, driving_model, score_stride, {
        "passes": passes, "scope": mc_scope, "members": members, "member_epochs": member_epochs,
        "map_score": attention_score, "smoothgrad_samples": smoothgrad_samples}))
    if epochs is not None:
        params["epochs"] = epochs
    if batch_size is not None:
        params["batch_size"] = batch_size
    if samples_per_epoch is not None:
        params["samples_per_epoch"] = samples_per_epoch
    deeproad = {"vgg_weights": vgg_weights, "standin": deeproad_standin, "input_size": deeproad_input,
                "score_stride": score_stride, "pca_frames": pca_frames}
    if "driving_model" in takes:
        deeproad.pop("score_stride")
    if "vgg_weights" in takes:
        params.update({k: v for k, v in deeproad.items() if v is not None or k in ("vgg_weights", "standin")})
    params.update({k: v for k, v in {"scoring": scoring, "tails": tails}.items() if v is not None})
    model = make(kind, **params)
    loaded = load_training_frames(model, dirs, side_cameras=side_cameras, skip_bad=skip_bad)
    for folder, report in loaded.reports.items():
        log.info("%s: %s", folder, report.summary())
    model.fit(loaded.frames, loaded.groups, extra_training=loaded.side, progress=show_progress())
    model.save(out)
    click.echo(f"wrote {out}: {model.gamma_.describe()}; {model.threshold_method_} theta(0.05)="
               f"{model.threshold(0.05):.6g}, filter {model.filter}, k={model.filter_k_}")


def _white_box_params(kind: str, takes: set[str], data: tuple[str, ...], driving_model: str | None,
                      score_stride: int | None, options: dict) -> dict:
    """Constructor parameters of a white-box kind (one whose class takes a `driving_model`)."""
    if "driving_model" not in takes:  # the options of another kind were refused by check_kind_options
        return {}
    if driving_model is None:
        raise DataError(f"--kind {kind} needs --driving-model (dave2, epoch, chauffeur or a model file)")
    params = {"driving_model": driving_model, **{k: v for k, v in options.items() if v is not None}}
    if score_stride is not None:
        params["score_stride"] = score_stride
    if "training_data" in takes:  # the ensemble trains its members on the monitor's own data
        params["training_data"] = list(data)
    return params


@monitor.command()
@click.option("--monitor", "monitor_file", required=True, type=click.Path(dir_okay=False), help="Monitor file.")
@click.option("--data", "data", required=True, multiple=True, help=DATA_HELP)
@click.argument("more_data", nargs=-1, type=click.Path())
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="SCORES.csv to write.")
@click.option("--epsilon", type=EPSILON, default=0.05, show_default=True, help="False-alarm rate of the alarm column.")
@click.option("--filter-k", type=click.IntRange(min=1), default=None, help="Moving-average length (default: stored).")
@click.option("--skip-bad", is_flag=True, help="Leave missing or corrupt frames unscored instead of failing.")
@click.option("--driving-model", default=None,
              help="White-box monitors: the model that drove the recordings; refused unless it is the monitor's.")
@exits_cleanly
def score(monitor_file, data, more_data, out, epsilon, filter_k, skip_bad, driving_model) -> None:
    """Score every centre frame of the recordings; one CSV row per frame, in recording order."""
    from selforacle.fileio import atomic_write_csv
    from selforacle.monitors import load_monitor
    from selforacle.monitors.pipeline import score_recordings

    dirs = existing_folders((*data, *more_data))
    check_outputs({"--out": out}, inputs={"--monitor": monitor_file}, recordings=dirs)
    model = load_monitor(monitor_file)
    if driving_model is not None:
        if not model.watches_driving_model:
            raise DataError(f"--driving-model applies to white-box monitors; {monitor_file} is a {model.kind}")
        model.check_driving_model(driving_model)
    for folder in dirs:
        model.check_recording(folder)  # a white-box kind or the forecaster refuses a run of another driving model
    table, reports = score_recordings(model, dirs, epsilon=epsilon, filter_k=filter_k,
                                      skip_bad=skip_bad)
    for folder, report in reports.items():
        if report.skipped or report.notes:
            log.info("%s: %s", folder, report.summary())
    atomic_write_csv(out, table)
    click.echo(f"wrote {out}: {len(table)} frames, {int(table['alarm'].sum())} with alarm at epsilon={epsilon}")


@monitor.command()
@click.argument("monitor_file", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print JSON on stdout instead of text.")
@exits_cleanly
def info(monitor_file, as_json) -> None:
    """Show a monitor file: kind, format, training data, preprocessing, gamma fit, thresholds, filter k."""
    from selforacle.monitors import load_monitor

    details = load_monitor(monitor_file).info()
    if as_json:
        details["thresholds"] = {str(k): v for k, v in details["thresholds"].items()}
        click.echo(json.dumps(details, indent=2, default=str))
        return
    click.echo(f"kind: {details['kind']} (format version {details['format_version']})")
    t = details["training"]
    click.echo(f"training: {t.get('frames')} frames from {t.get('runs')} run(s); {t.get('training_frames')} trained on"
               f" (+{t.get('extra_training_frames', 0)} side-camera), {t.get('calibration_frames')} calibration")
    click.echo(f"gamma fitted on: {t.get('gamma_fitted_on')}")
    if t.get("loss_per_epoch"):
        click.echo(f"loss per epoch: {', '.join(f'{v:.5f}' for v in t['loss_per_epoch'])}")
    click.echo(f"preprocessing: {details['preprocessing']}")
    click.echo(f"parameters: {details['params']}")
    if "driving_model" in details:
        click.echo(f"driving model: {details['driving_model']['name']} (weights sha256 {details['driving_model']['sha256']})")
    click.echo(details["gamma_fit"])
    if details.get("conformal"):
        click.echo(details["conformal"])
    click.echo(f"threshold method: {details['threshold_method']}")
    for eps, theta in details["thresholds"].items():
        click.echo(f"  epsilon={eps:g}: theta={theta:.6g}")
    click.echo(f"filter: {details['filter']}")
    click.echo(f"filter k: {details['filter_k']}")
    made = details.get("provenance", {})
    click.echo("made with: " + ", ".join(f"{k} {v}" for k, v in made.items()))


@monitor.command("kinds")
@click.option("--json", "as_json", is_flag=True, help="Print JSON on stdout instead of text.")
def list_kinds(as_json) -> None:
    """List the monitor kinds of the registry (plugins included): id, whether the study runs it, description."""
    from selforacle.monitors.registry import kinds, spec

    rows = [{"kind": k, "in_study": spec(k).in_study, "description": spec(k).description} for k in kinds()]
    if as_json:
        click.echo(json.dumps(rows, indent=2))
        return
    width = max(len(r["kind"]) for r in rows)
    for r in rows:
        click.echo(f"{r['kind']:<{width}}  {'study' if r['in_study'] else '     '}  {r['description']}")


@monitor.command("export")
@click.option("--monitor", "monitor_file", required=True, type=click.Path(dir_okay=False), help="Monitor file.")
@click.option("--format", "fmt", required=True, type=click.Choice(["torchscript", "onnx"]),
              help="TorchScript (torch.jit.load) or ONNX (onnxruntime).")
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="Exported file to write.")
@exits_cleanly
def export(monitor_file, fmt, out) -> None:
    """Export a single-image reconstructor's error graph, with theta per epsilon and filter k as metadata."""
    from selforacle.monitors import load_monitor
    from selforacle.monitors.export import export_monitor

    if Path(out).resolve() == Path(monitor_file).resolve():
        raise DataError("--out must differ from --monitor (the monitor file is the input)")
    meta = export_monitor(load_monitor(monitor_file), out, fmt)
    click.echo(f"wrote {out} ({fmt}): kind {meta['kind']}, filter k={meta['filter_k']}, "
               f"theta at epsilon " + ", ".join(f"{e}={t:.6g}" for e, t in meta["thresholds"].items()))


@click.command()
@click.argument("losses_csv", type=click.Path(dir_okay=False))
@click.option("--epsilon", type=EPSILON, required=True, help="False-alarm rate.")
@click.option("--column", default="loss", show_default=True, help="Column holding the errors.")
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="JSON file to write the fit to.")
@json_or_file_option("the fit")
@exits_cleanly
def threshold(losses_csv, epsilon, column, out, json_arg) -> None:
    """Fit a gamma (location 0) to a column of nominal errors; write shape, scale, threshold, epsilon as JSON.

    The fit goes to --out FILE and/or, with --json, to stdout. Empty cells (frames `monitor score --skip-bad`
    left unscored) are skipped and counted, as `evaluate` does.
    """
    from selforacle.fileio import atomic_write_json, json_text
    from selforacle.threshold import fit_gamma

    json_out, json_name, print_json = json_destination(json_arg, out)
    if json_out is None and not print_json:
        raise click.UsageError("give --out FILE for the fit (or --json to print it)")
    check_outputs({json_name: json_out}, inputs={"LOSSES_CSV": losses_csv})
    path = Path(losses_csv)
    values, unscored = read_loss_column(path, column)
    try:
        fit = fit_gamma(values)
    except DataError as exc:
        raise DataError(f"{path}: {exc}") from None
    theta = fit.threshold(epsilon)
    if not math.isfinite(theta):
        raise DataError(f"{path}: theta at epsilon={epsilon:g} is {theta} (epsilon too small for this gamma fit); "
                        "use a larger --epsilon")
    result = {"shape": fit.shape, "scale": fit.scale, "threshold": theta, "epsilon": epsilon}
    if json_out is not None:
        atomic_write_json(json_out, result)
    skipped = f"; {unscored} unscored (empty) cells skipped" if unscored else ""
    summary = f"{fit.describe()}; theta={theta:.6g} at epsilon={epsilon}{skipped}"
    if print_json:  # stdout holds the JSON alone
        click.echo(json_text(result))
        log.info(summary)
    else:
        click.echo(summary)


def read_loss_column(path: Path, column: str) -> tuple[list[float], int]:
    """The finite numbers of one CSV column and how many of its cells were empty (unscored frames)."""
    from selforacle.fileio import read_csv_table

    names, rows, lines = read_csv_table(path, f"a header with a {column!r} column")
    if column not in names:
        raise DataError(f"{path} has no column {column!r}; columns: {', '.join(names) or '(none)'}")
    at = names.index(column)
    values: list[float] = []
    unscored = 0
    for row, line in zip(rows, lines, strict=True):
        cell = row[at].strip()
        if not cell:
            unscored += 1
            continue
        try:
            value = float(cell)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise DataError(f"{path}, line {line}: {column!r} is not a finite number: {cell[:40]!r}")
        values.append(value)
    if not values:
        raise DataError(f"{path} has no scored rows" + (f" ({unscored} empty cells)" if unscored else ""))
    return values, unscored
