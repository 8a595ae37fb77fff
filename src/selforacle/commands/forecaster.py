"""`selforacle monitor train --kind forecaster`: labelled runs in, a forecaster file out (argument handling only)."""

from __future__ import annotations

from pathlib import Path

import click

from selforacle.errors import DataError


def train_forecaster(dirs: tuple[str, ...] | list[str], out: str, *, driving_model: str | None, seed: int,
                     threshold_method: str | None, inputs: str | None, learner: str,
                     labelling: str | None = None,
                     sources: tuple[str, ...] = ("image", "telemetry", "scores")) -> None:
    """Fit a forecaster of `driving_model` on the recordings `dirs` (the nominal ones give its threshold)."""
    from selforacle.monitors import load_monitor
    from selforacle.monitors.forecaster import NOMINAL, Forecaster, check_inputs, load_run, run_route
    from selforacle.monitors.pipeline import score_recording

    if driving_model is None:
        raise DataError("--kind forecaster needs --driving-model (the model that drove the runs)")
    files = [f.strip() for f in (inputs or "").split(",") if f.strip()]
    names = check_inputs([Path(f).stem for f in files])  # a privileged column is refused before anything is read
    input_monitors = {}
    for name, file in zip(names, files, strict=True):
        if not Path(file).is_file():
            raise DataError(f"--inputs: no monitor file {file}")
        input_monitors[name] = load_monitor(file)
    try:
        window, reaction, healing = (int(v) for v in (labelling or "30,50,60").split(","))
    except ValueError:
        raise DataError(f"--labelling is WINDOW,REACTION,HEALING in frames, got {labelling!r}") from None
    if window < 1 or reaction < 0 or healing < 0:
        raise DataError(f"--labelling needs window >= 1, reaction >= 0, healing >= 0, got {labelling!r}")
    forecaster = Forecaster(driving_model=driving_model, seed=seed, inputs=names, learner=learner,
                            window=window, reaction=reaction, healing=healing, sources=sources,
                            **({"threshold_method": threshold_method} if threshold_method else {}))
    labelled, nominal = [], []
    for folder in dirs:
        forecaster.check_recording(folder)
        scores = {n: score_recording(m, folder)[0]["loss"].to_numpy() for n, m in input_monitors.items()}
        run = load_run(folder, scores, names, run_route(folder) if forecaster.uses_route else None)
        (nominal if run.condition == NOMINAL else labelled).append(run)
    if not any(r.misbehaviour.any() for r in labelled):
        raise DataError("no misbehaviour in the labelled (non-nominal) runs: the forecaster has nothing to learn; "
                        "give recordings with the misbehaviour column and some failures")
    forecaster.fit_runs(labelled, nominal)
    forecaster.save(out)
    what = learner + (", route map" if forecaster.uses_route else "")
    click.echo(f"wrote {out}: forecaster of {driving_model} ({what}) on {len(labelled)} labelled and "
               f"{len(nominal)} nominal runs; {forecaster.threshold_method_} theta(0.05)="
               f"{forecaster.threshold(0.05):.6g}, k={forecaster.filter_k_}")
