"""Per-frame cost of the white-box kinds: batched scoring (what the study pays) and online latency (one core).

Run: .venv/bin/python -m benchmarks.bench_whitebox [--frames 12] [--online 6]
Both use one torch thread (torch.set_num_threads(1)). "batch ms/scored frame" is the cost of one scored frame
in batched scoring; "study ms/frame" divides it by the study's stride (`whitebox_study.STUDY_PARAMS`), and
"study min, 290k frames, 2 cores" = 290,000 x that / 2 cores / 60 (each run scored in one process, runs split
over the 2 cores). Online latency: `OnlineOracle.step` on one raw 160x320 frame (preprocess + passes + filter),
median over `--online` frames after one warm-up, with the kind's *default* settings and with the study's; 12 fps
leaves 83 ms per frame. Ensemble members are untrained copies of the architecture (the cost does not depend on
the weights); the shipped driving-model weights are used otherwise.

Times are CPU time of this process (`time.process_time`, one thread), not wall time: the shared 2-core machine
runs other jobs, and CPU time per frame is what one idle core would take (it ignores waiting for the core).
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

import numpy as np
import torch

from benchmarks.common import write_results
from selforacle.monitors import make
from selforacle.oracle import OnlineOracle
from selforacle.sdc.models import build_model
from selforacle.sim.synthetic import road_frames
from selforacle.study.kinds import base_kind
from selforacle.study.whitebox import STUDY_PARAMS

BUDGET_MS = 1000.0 / 12
STUDY_FRAMES = 290_000
DEFAULTS: dict[str, dict[str, Any]] = {"mcdropout": {}, "ensemble": {}, "attention": {},
                                       "attention-derivative": {"map_score": "derivative"}}


def build(kind: str, model: str, params: dict[str, Any], prepared: np.ndarray):
    """A fitted monitor of `kind` (ensemble: untrained members, no training)."""
    params = {k: v for k, v in params.items() if k not in ("member_epochs", "member_samples_per_epoch")}
    stride = int(params.pop("score_stride", 1))  # fitted unstrided: a few frames give a study stride no scores
    m = make(base_kind(kind), driving_model=model, calibration_split=0.5, **params)
    if base_kind(kind) == "ensemble":
        m.training_data = ("unused",)
        m.members_ = [build_model(model, **m.driver.params).eval() for _ in range(int(m.members))]
        m._fit = lambda frames, groups, progress: {}  # type: ignore[method-assign]
    m.fit(prepared)
    m.score_stride = stride
    return m


def batch_ms(m, prepared: np.ndarray) -> float:
    groups = np.zeros(len(prepared), dtype=np.int64)
    stride, m.score_stride = m.score_stride, 1
    started = time.process_time()
    s = m._score(prepared, groups)
    elapsed = time.process_time() - started
    m.score_stride = stride
    return 1000.0 * elapsed / max(1, int(np.isfinite(s).sum()))


def online_ms(m, raw: np.ndarray, n: int) -> float:
    oracle = OnlineOracle(m, 0.05)
    for f in raw[: m.context_frames + 1]:  # fill the context, warm up
        oracle.step(f)
    times = []
    for f in raw[m.context_frames + 1: m.context_frames + 1 + n]:
        started = time.process_time()
        oracle.step(f)
        times.append(1000.0 * (time.process_time() - started))
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=12, help="scored frames per batch measurement (after context)")
    parser.add_argument("--online", type=int, default=6, help="online frames timed per configuration")
    parser.add_argument("--models", default="dave2,epoch,chauffeur")
    parser.add_argument("--kinds", default="mcdropout,ensemble,attention,attention-derivative")
    args = parser.parse_args()
    torch.set_num_threads(1)
    raw = road_frames(args.frames + 24, seed=5)
    rows, online_rows = [], []
    for kind in args.kinds.split(","):
        for model in args.models.split(","):
            study = STUDY_PARAMS[kind]
            probe = make(base_kind(kind), driving_model=model)
            prepared = np.stack([probe.preprocess(f) for f in raw])
            m = build(kind, model, study, prepared)
            per = batch_ms(m, prepared)
            stride = int(study["score_stride"])
            minutes = STUDY_FRAMES * per / stride / 2 / 1000 / 60
            settings = {k: v for k, v in study.items() if k not in ("member_epochs", "member_samples_per_epoch")}
            rows.append(f"| {kind} | {model} | {settings} | {per:.1f} | {per / stride:.2f} | {minutes:.1f} |")
            for label, params in (("default", DEFAULTS[kind]), ("study", {**study, "score_stride": 1})):
                mon = build(kind, model, params, prepared)
                ms = online_ms(mon, raw, args.online)
                online_rows.append(f"| {kind} | {model} | {label} {params or ''} | {ms:.1f} | "
                                   f"{'yes' if ms <= BUDGET_MS else 'no'} |")
            print(rows[-1], online_rows[-2], online_rows[-1], sep="\n", flush=True)
            path = write(args, rows, online_rows)  # after every row: a cut-short run still leaves its figures
    print(f"wrote {path}")


def write(args: argparse.Namespace, rows: list[str], online_rows: list[str]):
    body = "\n".join([
        "## Batched scoring (the study's cost), one thread", "",
        "| kind | driving model | study settings | batch ms/scored frame | study ms/frame | study min, 290k frames, 2 cores |",
        "|---|---|---|---|---|---|", *rows, "",
        "## Online latency per frame (OnlineOracle.step, one thread; 12 fps = 83 ms)", "",
        "| kind | driving model | settings | median ms/frame | runs at 12 fps |", "|---|---|---|---|---|", *online_rows])
    return write_results("whitebox", "White-box monitors: scoring cost and online latency",
                         "python -m benchmarks.bench_whitebox " + " ".join(f"--{k} {v}" for k, v in vars(args).items()),
                         body)


if __name__ == "__main__":
    main()
