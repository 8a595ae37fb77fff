"""Monitors on a real Udacity recording: train on the first 70% of the frames, test on the remaining 30%.

Run: .venv/bin/python -m benchmarks.lake_validation --data ../shared/data/udacity-lake [--kinds sae,dae,cae,vae,lstm]
     [--options mse,mse:both,...] [--epochs N]

Each kind's network is trained once; every score option (`scoring[:tails]`, see selforacle.monitors.scores) is
then fitted on that network (its latent density, reference gammas and gamma threshold, on the monitor's own
calibration split). Reports, per kind and option: the share of held-out nominal frames with an alarm at epsilon
0.05 (filtered score >= theta, as `monitor score` writes it, and raw score >= theta), and the AUC-ROC separating
the held-out frames from the same frames under night, dusk, fog, snow and rain.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from sklearn.metrics import roc_auc_score

from benchmarks.common import write_results
from selforacle.data.recordings import load_frames, read_recording
from selforacle.filters import causal_mean
from selforacle.monitors import make
from selforacle.monitors.base import Monitor
from selforacle.sim.synthetic import darken, dusk, fog, rain, snow

CONDITIONS = {"night": lambda f: darken(f, 0.3), "dusk": lambda f: dusk(f, 0.5), "fog": lambda f: fog(f, 0.5),
              "snow": lambda f: snow(f, 0.05), "rain": lambda f: rain(f, 0.5)}
OPTIONS = ("mse", "mse:both", "ssim", "ssim:both", "gradient", "gradient:both", "vgradient+hgradient:both",
           "anisotropy:both", "hgradient+anisotropy:both", "mahalanobis", "mse+mahalanobis",
           "mse+ssim:both")
TARGET = {"night": 0.95, "fog": 0.95, "snow": 0.95, "rain": 0.95}


def parse_option(option: str) -> dict[str, str]:
    scoring, _, tails = option.partition(":")
    return {"scoring": scoring, "tails": tails or "upper"}


def auc(clean: np.ndarray, bad: np.ndarray) -> float:
    """AUC-ROC of the finite scores of shifted frames (`bad`) against those of clean frames (any two sizes)."""
    clean, bad = clean[np.isfinite(clean)], bad[np.isfinite(bad)]
    labels = np.r_[np.zeros(len(clean)), np.ones(len(bad))]
    return float(roc_auc_score(labels, np.r_[clean, bad]))


def prepare(monitor: Monitor, frames: np.ndarray) -> np.ndarray:
    """Raw camera frames -> the monitor's prepared frames."""
    return np.stack([monitor.preprocess(f) for f in frames])


def train_base(kind: str, train: np.ndarray, params: dict) -> tuple[Monitor, float]:
    """One network of `kind` trained with the plain error on prepared frames, and its training time in s."""
    base = make(kind, **params)
    t = time.perf_counter()
    base.fit(train)
    return base, time.perf_counter() - t


def alarm_rates(monitor: Monitor, scores: np.ndarray, epsilon: float = 0.05,
                theta: float | None = None) -> tuple[float, float]:
    """Share of frames alarmed at `epsilon`: filtered score (causal mean over k, as `monitor score` writes it)
    >= theta, and raw score >= theta; theta is the monitor's own at `epsilon` unless given."""
    theta = monitor.threshold(epsilon) if theta is None else theta
    filtered = causal_mean(scores, monitor.filter_k_)
    return (float(np.mean(filtered[np.isfinite(filtered)] >= theta)),
            float(np.mean(scores[np.isfinite(scores)] >= theta)))


def evaluate_kind(kind: str, raw: np.ndarray, split: int, epochs: int | None,
                  options: list[str]) -> list[dict[str, float | str]]:
    """Train one network of `kind`, then fit and test every score option on it."""
    params = {"seed": 0} | ({"epochs": epochs} if epochs else {})
    base = make(kind, **params)
    train = prepare(base, raw[:split])
    base, train_s = train_base(kind, train, params)
    test = raw[split:]
    clean_frames = prepare(base, test)
    shifted = {name: prepare(base, corrupt(test)) for name, corrupt in CONDITIONS.items()}
    rows = []
    for option in options:
        t = time.perf_counter()
        m = make(kind, **params, **parse_option(option)).fit(train, pretrained=base)
        clean = m.score(clean_frames)
        filtered_rate, raw_rate = alarm_rates(m, clean)
        row: dict[str, float | str] = {
            "kind": kind, "option": option, "name": m.display_name, "train_s": train_s, "ks": m.gamma_.ks_statistic,
            "k": m.filter_k_, "alarm_rate_filtered": filtered_rate, "alarm_rate_raw": raw_rate}
        for name, frames in shifted.items():
            row[f"auc_{name}"] = auc(clean, m.score(frames))
        row["score_s"] = time.perf_counter() - t
        rows.append(row)
    return rows


def meets_target(row: dict) -> bool:
    return row["alarm_rate_filtered"] <= 0.08 and all(row[f"auc_{c}"] >= v for c, v in TARGET.items())


def format_row(r: dict) -> str:
    aucs = " | ".join(f"{r[f'auc_{c}']:.3f}" for c in CONDITIONS)
    return (f"| {r['kind']} | `{r['option']}` | {r['alarm_rate_filtered']:.1%} | {r['alarm_rate_raw']:.1%} | {aucs} | "
            f"{r['ks']:.3f} | {r['k']} | {'yes' if meets_target(r) else ''} |")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--data", default="../shared/data/udacity-lake")
    parser.add_argument("--kinds", default="sae,dae,cae,vae,lstm")
    parser.add_argument("--options", default=",".join(OPTIONS), help="scoring[:tails] options, comma-separated")
    parser.add_argument("--epochs", type=int, default=None, help="default: each kind's default")
    args = parser.parse_args()
    rec = read_recording(args.data)
    raw, _, report = load_frames(rec)
    split = int(round(0.7 * len(raw)))
    print(report.summary(), f"train on {split}, test on {len(raw) - split}", flush=True)
    options = args.options.split(",")
    lines, training = [], []
    command = (f"python -m benchmarks.lake_validation --data {args.data} --kinds {args.kinds}"
               + (f" --epochs {args.epochs}" if args.epochs else "")
               + (f" --options {args.options}" if args.options != ",".join(OPTIONS) else ""))
    for kind in args.kinds.split(","):
        rows = evaluate_kind(kind, raw, split, args.epochs, options)
        training.append(f"{kind} {rows[0]['train_s']:.0f} s")
        for r in rows:
            lines.append(format_row(r))
            print(lines[-1], f"({r['score_s']:.0f} s)", flush=True)
        body = (f"Recording: `{args.data}` ({len(raw)} real Udacity lake-track frames); trained on the first {split} "
                f"frames (the monitor's own 20% calibration split held out of those), tested on the last "
                f"{len(raw) - split}. Epochs: {args.epochs or 'defaults'}. One network per kind, trained with the "
                f"plain error; every option is fitted on it (training: {', '.join(training)}).\n\n"
                "| kind | option | alarms on held-out nominal, eps 0.05 (filtered) | same, raw score | "
                + " | ".join(f"AUC {c}" for c in CONDITIONS) + " | KS of gamma fit | filter k | target met |\n"
                "|---|---|---|---|" + "---|" * len(CONDITIONS) + "---|---|---|\n"
                + "\n".join(lines) + "\n\nOption `scoring:tails` (`selforacle monitor train --score S --tails T`; "
                "no `:tails` = upper). Night = brightness x0.3; dusk = halfway to night (x0.65) with the "
                "simulator's warm dusk cast; fog = 50% blend towards grey 200 (contrast loss); snow = 5% white "
                "speckle + slight whitening; rain = the simulator's rain at intensity 0.5 (wet-lens smear, streaks; "
                "`selforacle.sim.synthetic`). Target met: AUC >= 0.95 for night, fog, snow and rain and at most "
                "8% filtered alarms on held-out nominal frames.")
        path = write_results("lake-validation", "Monitors on the real Udacity lake recording", command, body)
    print(path)


if __name__ == "__main__":
    main()
