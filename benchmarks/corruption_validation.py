"""Monitors against the ImageNet-C corruptions (Hendrycks and Dietterich, ICLR 2019) on a real Udacity recording.

Run: .venv/bin/python -m benchmarks.corruption_validation --data ../shared/data/udacity-lake [--kinds sae]
     [--options mse,hgradient+anisotropy:both,...] [--calibration-blocks 1,5] [--train 1100] [--test 500]
     [--corrupt-every 3] [--epochs N]

Needs the `bench` extra (`pip install 'selforacle[bench]'`): the corruptions are the `imagecorruptions` package's
(the maintained `imagecorruptions-imaug` distribution), not this project's effects. The first --train frames of the
recording train each network (the monitor's own calibration split is held out among them, spread over
--calibration-blocks segments); the next --test frames are held out, all of them later in the recording than every
calibration frame. Reported per kind, score option (`scoring[:tails]`, see selforacle.monitors.scores) and number
of calibration blocks: the share of held-out nominal frames with an alarm at epsilon 0.05 (as
`benchmarks.lake_validation` measures it), and, per corruption and severity 1-5, the AUC-ROC separating the held-out
frames from every --corrupt-every-th held-out frame under that corruption (applied to the 320x160 camera frame, then
prepared as the monitor prepares any frame; seeded, so a rerun corrupts the same way).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.common import publish_section
from benchmarks.lake_validation import alarm_rates, auc, parse_option, prepare, train_base
from selforacle.data.recordings import load_frames, read_recording
from selforacle.errors import DataError, SelfOracleError
from selforacle.monitors import make
from selforacle.report.tables import markdown_rows

#: family -> the imagecorruptions names benchmarked (ImageNet-C's weather, digital, noise and blur groups).
FAMILIES: dict[str, tuple[str, ...]] = {
    "weather": ("fog", "snow", "frost", "brightness"),
    "digital": ("contrast", "jpeg_compression", "pixelate"),
    "noise": ("gaussian_noise", "shot_noise"),
    "blur": ("motion_blur", "defocus_blur"),
}
CORRUPTIONS: tuple[str, ...] = tuple(c for names in FAMILIES.values() for c in names)
SEVERITIES: tuple[int, ...] = (1, 2, 3, 4, 5)
OPTIONS = ("mse", "gradient:both", "vgradient+hgradient:both", "hgradient+anisotropy:both")
#: Criterion for weather and digital corruptions: AUC-ROC at least this from severity 3 on, and at severity 1.
AUC_SEVERE, AUC_MILD = 0.95, 0.80
#: Training augmentation of a network (`--augment`): the paper's, flips and shifts only, or none.
AUGMENTATIONS: dict[str, dict[str, bool]] = {"all": {}, "geometric": {"photometric_augment": False},
                                             "none": {"augment": False}}
ALARM_LIMIT = 0.07
INSTALL = "pip install 'selforacle[bench]'"


def corruptor():
    """imagecorruptions' `corrupt` function, or SelfOracleError saying how to install it."""
    try:
        from imagecorruptions import corrupt
    except ImportError as exc:
        raise SelfOracleError(f"this benchmark needs the imagecorruptions package ({exc}): {INSTALL}") from None
    return corrupt


def family_of(corruption: str) -> str:
    return next(f for f, names in FAMILIES.items() if corruption in names)


def corrupt_frames(frames: np.ndarray, corruption: str, severity: int, seed: int = 0) -> np.ndarray:
    """Each raw camera frame under one ImageNet-C corruption at `severity`; seeded per corruption and severity."""
    corrupt = corruptor()
    np.random.seed(seed + 100 * CORRUPTIONS.index(corruption) + severity)  # the package draws from numpy's global RNG
    return np.stack([corrupt(f, corruption_name=corruption, severity=severity) for f in frames])


def meets(aucs: dict[tuple[str, int], float], alarm: float) -> bool:
    """The criterion: weather and digital AUC >= 0.95 from severity 3, >= 0.80 at severity 1, alarms <= 7%."""
    strict = [c for f in ("weather", "digital") for c in FAMILIES[f]]
    return (alarm <= ALARM_LIMIT and all(aucs[c, s] >= AUC_SEVERE for c in strict for s in SEVERITIES if s >= 3)
            and all(aucs[c, 1] >= AUC_MILD for c in strict))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="../shared/data/udacity-lake")
    parser.add_argument("--kinds", default="sae")
    parser.add_argument("--options", default=",".join(OPTIONS), help="scoring[:tails] options, comma-separated")
    parser.add_argument("--calibration-blocks", default="1,5",
                        help="calibration split spread over N segments of the training frames; comma-separated")
    parser.add_argument("--augment", default="all",
                        help="training augmentation of each network: all (the paper's), geometric (flip and shift "
                             "only) or none; comma-separated")
    parser.add_argument("--train", type=int, default=1100, help="first frames: training and calibration")
    parser.add_argument("--test", type=int, default=500, help="the next frames: held out")
    parser.add_argument("--corrupt-every", type=int, default=3, help="corrupt every N-th held-out frame")
    parser.add_argument("--epochs", type=int, default=None, help="default: each kind's default")
    args = parser.parse_args()
    corruptor()  # fail before loading and training when the package is missing
    rec = read_recording(args.data)
    if len(rec) < args.train + args.test:
        raise DataError(f"{args.data} has {len(rec)} frames; --train {args.train} + --test {args.test} need more")
    raw, _, report = load_frames(rec, rows=range(args.train + args.test))
    held_out = raw[args.train:]
    corrupted_rows = held_out[::args.corrupt_every]
    print(report.summary(), f"train on {args.train}, hold out {len(held_out)}, corrupt {len(corrupted_rows)}",
          flush=True)
    options = args.options.split(",")
    blocks = [int(b) for b in args.calibration_blocks.split(",")]
    augmentations = args.augment.split(",")
    unknown = sorted(set(augmentations) - set(AUGMENTATIONS))
    if unknown:
        raise SelfOracleError(f"--augment {','.join(unknown)}: not one of {', '.join(AUGMENTATIONS)}")
    t0 = time.perf_counter()
    monitors, training = {}, []
    for kind in args.kinds.split(","):
        params = {"seed": 0} | ({"epochs": args.epochs} if args.epochs else {})
        train = prepare(make(kind, **params), raw[:args.train])
        for b, aug in ((b, aug) for aug in augmentations for b in blocks):
            net = params | {"calibration_blocks": b} | AUGMENTATIONS[aug]
            base, train_s = train_base(kind, train, net)
            training.append(f"{kind} ({b} block{'s' if b > 1 else ''}, augmentation {aug}) {train_s:.0f} s")
            for option in options:
                m = make(kind, **net, **parse_option(option)).fit(train, pretrained=base)
                monitors[kind, option, b, aug] = m
    clean = {key: m.score(prepare(m, held_out)) for key, m in monitors.items()}
    aucs: dict[tuple, dict[tuple[str, int], float]] = {key: {} for key in monitors}
    for corruption in CORRUPTIONS:
        t = time.perf_counter()
        for severity in SEVERITIES:
            frames = corrupt_frames(corrupted_rows, corruption, severity)
            prepared: dict[tuple, np.ndarray] = {}
            for key, m in monitors.items():
                pre = m.preprocessing.to_dict()
                pre_key = tuple(sorted(pre.items()))
                if pre_key not in prepared:
                    prepared[pre_key] = prepare(m, frames)
                aucs[key][corruption, severity] = auc(clean[key], m.score(prepared[pre_key]))
        print(f"{corruption}: {time.perf_counter() - t:.0f} s", flush=True)
    rows, summary = [], []
    for key, m in monitors.items():
        kind, option, b, aug = key
        filtered, raw_rate = alarm_rates(m, clean[key])
        conformal = alarm_rates(m, clean[key], theta=m.conformal_.threshold(0.05))[0]  # whatever the method
        strict = [aucs[key][c, s] for f in ("weather", "digital") for c in FAMILIES[f] for s in SEVERITIES if s >= 3]
        mild = [aucs[key][c, 1] for f in ("weather", "digital") for c in FAMILIES[f]]
        summary.append([kind, f"`{option}`", b, aug, f"{filtered:.1%}", f"{raw_rate:.1%}", f"{conformal:.1%}",
                        f"{m.gamma_.ks_statistic:.3f}",
                        m.filter_k_, f"{min(strict):.3f}", f"{min(mild):.3f}",
                        "yes" if meets(aucs[key], filtered) else ""])
        for corruption in CORRUPTIONS:
            rows.append([kind, f"`{option}`", b, aug, family_of(corruption), corruption,
                         *(f"{aucs[key][corruption, s]:.3f}" for s in SEVERITIES)])
    command = (f"python -m benchmarks.corruption_validation --data {args.data} --kinds {args.kinds} "
               f"--calibration-blocks {args.calibration_blocks} --augment {args.augment} --train {args.train} --test {args.test} "
               f"--corrupt-every {args.corrupt_every}" + (f" --epochs {args.epochs}" if args.epochs else "")
               + (f" --options {args.options}" if args.options != ",".join(OPTIONS) else ""))
    head = ["kind", "option", "calibration blocks", "augmentation", "alarms on held-out nominal, eps 0.05 (filtered)",
            "same, raw score", "same, conformal threshold (filtered)", "KS of gamma fit", "filter k", "lowest AUC weather+digital, severity 3-5",
            "lowest AUC weather+digital, severity 1", "criterion met"]
    summary_table = "\n".join(markdown_rows(head, [[str(v) for v in r] for r in summary]))
    intro = (f"Recording: `{args.data}` ({len(rec)} real Udacity lake-track frames, {report.summary()}). Each network "
             f"is trained on the first {args.train} frames, with the plain error (training: {', '.join(training)}); "
             f"the monitor's 20% calibration split is held out among them, as the last 20% of each of N equal "
             f"segments (calibration blocks). Every option is fitted on that network. Held out: the next "
             f"{len(held_out)} frames, all later than every calibration frame; the alarm rates are measured on "
             f"them. Corrupted: one held-out frame in {args.corrupt_every} ({len(corrupted_rows)} frames), each "
             f"corruption and severity of the `imagecorruptions` package applied to the 320x160 camera frame before "
             f"the monitor's own crop and resize. AUC-ROC: the {len(held_out)} clean held-out scores against the "
             f"{len(corrupted_rows)} corrupted ones. Epochs: {args.epochs or 'defaults'}. Total "
             f"{time.perf_counter() - t0:.0f} s.\n\n"
             f"Criterion: AUC-ROC >= {AUC_SEVERE} at severities 3-5 and >= {AUC_MILD} at severity 1 for every "
             f"weather and digital corruption, and at most {ALARM_LIMIT:.0%} filtered alarms on the held-out "
             f"nominal frames.\n\n{summary_table}\n\nAUC-ROC per corruption and severity:\n\n")
    head = ["kind", "option", "calibration blocks", "augmentation", "family", "corruption", *(f"severity {s}" for s in SEVERITIES)]
    body = intro + "\n".join(markdown_rows(head, [[str(v) for v in r] for r in rows]))
    publish_section("corruptions", "Monitors against the ImageNet-C corruptions on real Udacity recordings",
                    f"Recording `{args.data}`", command, body)


if __name__ == "__main__":
    main()
