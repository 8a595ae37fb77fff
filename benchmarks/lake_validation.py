"""Monitors on a real Udacity recording: train on the first 70% of the frames, test on the remaining 30%.

Run: .venv/bin/python -m benchmarks.lake_validation --data ../shared/data/udacity-lake [--kinds sae,dae,cae,vae,lstm]

Reports, per kind: the share of held-out nominal frames with an alarm at epsilon 0.05 (filtered score >= theta,
as `monitor score` writes it, and raw error >= theta), and the AUC-ROC separating the held-out frames from the
same frames darkened (night), with synthetic fog (contrast loss) and with snow-like speckle.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from sklearn.metrics import roc_auc_score

from benchmarks.common import write_results
from selforacle.data.recordings import load_frames, read_recording
from selforacle.data.synthetic import darken, fog, snow
from selforacle.filters import causal_mean
from selforacle.monitors import make

CONDITIONS = {"night": lambda f: darken(f, 0.3), "fog": lambda f: fog(f, 0.5), "snow": lambda f: snow(f, 0.05)}


def evaluate(kind: str, raw: np.ndarray, split: int, epochs: int | None) -> dict[str, float]:
    params = {"seed": 0} | ({"epochs": epochs} if epochs else {})
    m = make(kind, **params)
    prep = lambda frames: np.stack([m.preprocess(f) for f in frames])  # noqa: E731
    t = time.perf_counter()
    m.fit(prep(raw[:split]))
    train_s = time.perf_counter() - t
    test = raw[split:]
    clean = m.score(prep(test))
    theta = m.threshold(0.05)
    filtered = causal_mean(clean, m.filter_k_)
    out = {"train_s": train_s, "ks": m.gamma_.ks_statistic, "k": m.filter_k_,
           "alarm_rate_filtered": float(np.nanmean(filtered[np.isfinite(filtered)] >= theta)),
           "alarm_rate_raw": float(np.mean(clean[np.isfinite(clean)] >= theta))}
    for name, corrupt in CONDITIONS.items():
        bad = m.score(prep(corrupt(test)))
        ok = np.isfinite(clean) & np.isfinite(bad)
        labels = np.r_[np.zeros(ok.sum()), np.ones(ok.sum())]
        out[f"auc_{name}"] = float(roc_auc_score(labels, np.r_[clean[ok], bad[ok]]))
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--data", default="../shared/data/udacity-lake")
    parser.add_argument("--kinds", default="sae,dae,cae,vae,lstm")
    parser.add_argument("--epochs", type=int, default=None, help="default: each kind's default")
    args = parser.parse_args()
    rec = read_recording(args.data)
    raw, _, report = load_frames(rec)
    split = int(round(0.7 * len(raw)))
    print(report.summary(), f"train on {split}, test on {len(raw) - split}", flush=True)
    rows = []
    for kind in args.kinds.split(","):
        r = evaluate(kind, raw, split, args.epochs)
        rows.append(f"| {kind} | {r['alarm_rate_filtered']:.1%} | {r['alarm_rate_raw']:.1%} | {r['auc_night']:.3f} | "
                    f"{r['auc_fog']:.3f} | {r['auc_snow']:.3f} | {r['ks']:.3f} | {r['k']} | {r['train_s']:.0f} |")
        print(rows[-1], flush=True)
    body = (f"Recording: `{args.data}` ({len(raw)} real Udacity lake-track frames); trained on the first {split} "
            f"frames (the monitor's own 20% calibration split held out of those), tested on the last "
            f"{len(raw) - split}. Epochs: {args.epochs or 'defaults'}.\n\n"
            "| kind | alarms on held-out nominal, eps 0.05 (filtered) | same, raw error | AUC night | AUC fog | "
            "AUC snow | KS of gamma fit | filter k | training s |\n|---|---|---|---|---|---|---|---|---|\n"
            + "\n".join(rows) + "\n\nNight = brightness x0.3; fog = 50% blend towards grey 200 (contrast loss); "
            "snow = 5% white speckle + slight whitening (`selforacle.data.synthetic`).")
    print(write_results("lake-validation", "Monitors on the real Udacity lake recording",
                        f"python -m benchmarks.lake_validation --data {args.data} --kinds {args.kinds}", body))


if __name__ == "__main__":
    main()
