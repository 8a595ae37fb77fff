"""Does the driving model's own view of the frame help the forecaster? Measured on a finished study, read only.

    PYTHONPATH=src .venv/bin/python -m benchmarks.forecaster_model_features --study DIR --cache DIR

Per frame, the run's own driving model (its shipped weights) gives four values: its steering, the norm of the
activation that enters its output layer (DAVE-2's 10 units, Epoch's 1,024, Chauffeur's 64 LSTM units over the last
frames, as it drives), the share of those units that are positive, and how far that activation has turned from
the run's own start (one minus the cosine to the mean activation of the run's first 120 frames, causal). They
enter the forecaster as extra input values beside the frame statistics and the telemetry, and the same
leave-one-track-out cross-fit as benchmarks/forecaster_study.py scores them, strict protocol over the
unexpected-condition runs' windows. Writes benchmarks/results-forecaster-model-features.md.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from benchmarks.common import write_results  # noqa: E402
from benchmarks.forecaster_study import LABELLING, ReadOnlyStore, aucs, evaluate, fmt  # noqa: E402
from selforacle.data.recordings import load_frames, read_recording  # noqa: E402
from selforacle.fileio import replacing  # noqa: E402
from selforacle.forecaster import Forecaster, RunData  # noqa: E402
from selforacle.sdc.agent import load_agent  # noqa: E402
from selforacle.sdc.model_input import to_tensor_layout  # noqa: E402
from selforacle.sim.conditions import STRESSORS  # noqa: E402
from selforacle.study.forecasting import StudyData, StudyRun, cross_fit, folds, study_runs  # noqa: E402

NAMES: tuple[str, ...] = ("model_steering", "model_norm", "model_active", "model_turn")
BASELINE = 120
BATCH = 256


def penultimate(agent, x: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """(steering, activation entering the output layer) of each preprocessed frame of one run, in order, as the
    agent computes them while driving (Chauffeur: its LSTM over the last `sequence_length` frames)."""
    model = agent.model
    with torch.inference_mode():
        if agent.name == "chauffeur":
            feats = torch.cat([model.frame_features(x[i:i + BATCH]) for i in range(0, len(x), BATCH)])
            length = agent.sequence_length
            hidden = []
            for t in range(len(feats)):
                out, _ = model.rnn(feats[max(0, t - length + 1):t + 1].unsqueeze(0))
                hidden.append(out[0, -1])
            act = torch.stack(hidden)
            steer = model.out(act).squeeze(-1)
        else:
            parts = [model.head[:-1](model.features(x[i:i + BATCH] / 127.5 - 1.0)) for i in range(0, len(x), BATCH)]
            act = torch.cat(parts)
            steer = model.head[-1](act).squeeze(-1)
    return steer.clamp(-1, 1).numpy().astype(np.float64), act.numpy().astype(np.float64)


def model_values(steer: np.ndarray, act: np.ndarray) -> np.ndarray:
    """(n, 4) per-frame values (`NAMES`), each computable online from the frames up to its own."""
    norm = np.linalg.norm(act, axis=1)
    active = (act > 0).mean(axis=1)
    counts = np.minimum(np.arange(1, len(act) + 1), BASELINE)[:, None]
    sums = np.cumsum(act, axis=0)
    base = np.where(np.arange(len(act))[:, None] < BASELINE, sums, sums[min(BASELINE, len(act)) - 1]) / counts
    cos = (act * base).sum(axis=1) / (norm * np.linalg.norm(base, axis=1) + 1e-9)
    return np.column_stack([steer, norm, active, 1.0 - cos])


def run_values(run: StudyRun, agents: dict, cache: Path) -> np.ndarray:
    path = cache / f"model-{run.name}.npz"
    if path.is_file():
        return np.load(path, allow_pickle=False)["values"]
    agent = agents.setdefault(run.model, load_agent(run.model))
    prep = agent.preprocessing
    frames, kept, _ = load_frames(read_recording(run.recording), transform=lambda f: to_tensor_layout(prep(f)))
    values = model_values(*penultimate(agent, torch.from_numpy(np.ascontiguousarray(frames))))
    with replacing(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, values=values)
    return values


class WithModelValues(StudyData):
    """`data` whose base rows end with the run's driving-model values (`NAMES`)."""

    def __init__(self, data: StudyData, values: dict[str, np.ndarray]) -> None:
        super().__init__(data.store, list(data.runs.values()), NAMES, None)
        self.data, self.values = data, values

    def __getitem__(self, name: str) -> RunData:
        if name not in self._data:
            d = self.data[name]
            self._data[name] = RunData(d.name, np.column_stack([d.base, self.values[name]]), d.misbehaviour,
                                       d.condition, d.track, d.model, d.extra)
        return self._data[name]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--study", type=Path, required=True)
    p.add_argument("--cache", type=Path, required=True, help="the forecaster benchmark's cache, outside the study")
    p.add_argument("--models", default=None, help="driving models to measure, comma-separated (default: all)")
    args = p.parse_args(argv)
    study = args.study.resolve()
    if study in args.cache.resolve().parents:
        raise SystemExit("--cache must lie outside the study folder")
    torch.set_num_threads(1)
    store = ReadOnlyStore(study / "results.sqlite")
    runs = study_runs(store, study)
    if args.models:
        runs = [r for r in runs if r.model in args.models.split(",")]
        if not runs:
            raise SystemExit(f"--models {args.models}: no run of the study")
    plain = StudyData(store, runs, (), args.cache)
    started, agents = time.perf_counter(), {}
    values = {}
    for i, r in enumerate(runs):
        values[r.name] = run_values(r, agents, args.cache)
        if len(values[r.name]) != len(plain[r.name]):
            raise SystemExit(f"{r.name}: {len(values[r.name])} model values for {len(plain[r.name])} frames")
        print(f"{i + 1}/{len(runs)} {r.name}", flush=True)
    read_s = time.perf_counter() - started
    extended = WithModelValues(plain, values)
    loto = folds(runs, "track")
    rows = []
    for learner in ("fusion", "hgb"):
        for label, data, sources, ins in (("image + telemetry", plain, ("image", "telemetry"), ()),
                                          ("image + telemetry + driving model", extended,
                                           ("image", "telemetry", "scores"), NAMES),
                                          ("driving model only", extended, ("scores",), NAMES)):
            t0 = time.perf_counter()
            res = evaluate(label, cross_fit(loto, data, lambda m, learner=learner, sources=sources, ins=ins: Forecaster(
                driving_model=m, learner=learner, sources=sources, inputs=ins, **LABELLING)), data)
            weather = res["windows"][~res["windows"]["condition"].isin(STRESSORS)]
            w = aucs(weather)
            rows.append(f"| {learner} | {label} | {fmt(res['total']['prc'], res['total']['prc_ci'])} | "
                        f"{fmt(res['total']['roc'], res['total']['roc_ci'])} | {fmt(w['prc'], w['prc_ci'])} | "
                        f"{fmt(w['roc'], w['roc_ci'])} | {res['alarm_rate']:.4f} | {time.perf_counter() - t0:.0f} s |")
            print(rows[-1], flush=True)
    body = (f"Study folder `{args.study}` ({len(runs)} runs of {', '.join(sorted({r.model for r in runs}))}). Leave one track out per driving model, strict protocol "
            f"(window {LABELLING['window']}, reaction {LABELLING['reaction']}, healing {LABELLING['healing']} "
            "frames), 95% bootstrap intervals resampling runs. *All unexpected*: every unexpected-condition run, "
            "stressors included; *weather*: without the stressor runs (delay, speed), the study's Table 1 scope. "
            f"Driving-model values ({', '.join(NAMES)}): read in {read_s:.0f} s.\n\n"
            "| learner | inputs | AUC-PRC all unexpected | AUC-ROC | AUC-PRC weather | AUC-ROC | nominal frame "
            "alarm rate @0.05 | time |\n|---|---|---|---|---|---|---|---|\n" + "\n".join(rows))
    command = (f"PYTHONPATH=src .venv/bin/python -m benchmarks.forecaster_model_features --study {args.study} "
               "--cache DIR" + (f" --models {args.models}" if args.models else ""))
    print(f"wrote {write_results('forecaster-model-features', 'Forecaster: the driving model as an input', command, body)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
