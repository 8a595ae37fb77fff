"""What the deep ensemble's training budget costs in prediction quality, on one driving model's runs of a study.

    .venv/bin/python -m benchmarks.ensemble_budget --study DIR [--model dave2] [--budgets 5x2x2000,5x1x2000,...]

The study chooses its white-box settings by measuring, on a subset, what each cheaper choice costs. The ensemble's cost is the training of its members (M members x E epochs x S samples per epoch), so this
trains the ensemble of one driving model at each budget `MxExS`, exactly as the study does (`study/kinds.py`:
calibrated on the last 40% of the study's collected nominal recordings, score stride 60), scores that model's
grid recordings, and gives the strict-protocol AUCs over its unexpected-condition runs (window 30, reaction 50,
healing 60 frames, the monitor's own filter). Members train in a scratch cache ($SELFORACLE_CACHE), so the
study's own cache is left as it is. Writes benchmarks/results-ensemble-budget.md.
"""

from __future__ import annotations

import argparse
import json
import os
import sqlite3
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from benchmarks.common import publish  # noqa: E402


def parse_budget(text: str) -> dict[str, int]:
    """'5x2x2000' -> members 5, member_epochs 2, member_samples_per_epoch 2000."""
    members, epochs, samples = (int(v) for v in text.split("x"))
    return {"members": members, "member_epochs": epochs, "member_samples_per_epoch": samples}


def study_runs(study: Path, model: str) -> pd.DataFrame:
    """(setting id, recording folder, condition) of the model's grid runs, and their per-frame misbehaviour flags."""
    with sqlite3.connect(f"file:{study / 'results.sqlite'}?mode=ro", uri=True) as db:
        runs = pd.read_sql("SELECT id, info, condition FROM settings WHERE model = ?", db, params=(model,))
        frames = pd.read_sql("SELECT setting_id, frame, misbehaviour FROM frames", db)
    runs["info"] = [json.loads(info)["recording"] for info in runs["info"]]
    return runs.rename(columns={"info": "recording"}), frames[frames["setting_id"].isin(runs["id"])]


def score_recording(monitor, recording: Path) -> np.ndarray:
    """The monitor's loss on every frame of a recording (NaN on frames it does not score), as the study's
    `score_run` computes it."""
    from selforacle.data.recordings import load_frames_shared, read_recording

    rec = read_recording(recording)
    groups = np.zeros(len(rec), dtype=np.int64)
    batch, rows = load_frames_shared(rec, {"m": (monitor.preprocess, monitor.score_mask(groups))})["m"]
    return monitor.score_rows(batch, rows, groups)


def measure(study: Path, model: str, budget: str, runs: pd.DataFrame, frames: pd.DataFrame) -> dict[str, object]:
    from selforacle.evaluation.labelling import label_scores
    from selforacle.evaluation.metrics import auc_scores
    from selforacle.monitors import make
    from selforacle.monitors.pipeline import load_training_frames
    from selforacle.study.kinds import whitebox_params

    collect = sorted(str(d) for d in (study / "data").glob("collect-*"))
    params = whitebox_params("ensemble", model, seed=0, quick=False, training_data=collect) | parse_budget(budget)
    monitor = make("ensemble", **params)
    data = load_training_frames(monitor, collect, fraction=(0.6, 1.0))
    started = time.perf_counter()
    monitor.fit(data.frames, data.groups, progress=False)
    fit_s = time.perf_counter() - started
    started = time.perf_counter()
    parts = []
    for sid, recording, condition in runs.itertuples(index=False):
        if condition == "nominal":
            continue  # the strict protocol: unexpected-condition runs only
        run = Path(recording).name
        loss = score_recording(monitor, study / recording)
        flags = frames[frames["setting_id"] == sid].sort_values("frame")
        if len(flags) != len(loss):
            raise SystemExit(f"{run}: {len(loss)} frames recorded, {len(flags)} in the store")
        parts.append(pd.DataFrame({"run": run, "frame": flags["frame"].to_numpy(),
                                   "misbehaviour": flags["misbehaviour"].to_numpy(), "loss": loss}))
    score_s = time.perf_counter() - started
    windows = label_scores(pd.concat(parts, ignore_index=True), filter_k=int(monitor.filter_k_))
    roc, prc = auc_scores(windows)
    anomalous = int((windows["kind"] == "anomalous").sum())
    return {"budget": budget, "train batches": int(np.ceil(parse_budget(budget)["member_samples_per_epoch"] / 64))
            * parse_budget(budget)["member_epochs"] * parse_budget(budget)["members"],
            "training s": round(fit_s, 1), "members from cache": int(monitor.training_["members_from_cache"]),
            "scoring s": round(score_s, 1), "filter k": int(monitor.filter_k_),
            "strict AUC-ROC": round(float(roc), 3), "strict AUC-PRC": round(float(prc), 3),
            "anomalous / windows": f"{anomalous} / {len(windows)}"}


def reference(study: Path, model: str, name: str, runs: pd.DataFrame, frames: pd.DataFrame) -> dict[str, object]:
    """The same AUCs for a monitor the study already scored (its stored losses and filter), on the same runs."""
    from selforacle.evaluation.labelling import label_scores
    from selforacle.evaluation.metrics import auc_scores

    unexpected = runs[runs["condition"] != "nominal"]
    with sqlite3.connect(f"file:{study / 'results.sqlite'}?mode=ro", uri=True) as db:
        infos = dict(db.execute("SELECT name, info FROM monitors WHERE name IN (?, ?)", (name, f"{name}-{model.upper()}")))
        losses = pd.read_sql("SELECT setting_id, frame, loss FROM distances WHERE monitor = ?", db, params=(name,))
    filter_k = int(json.loads(infos.get(f"{name}-{model.upper()}") or infos[name])["filter_k"])
    table = frames.merge(losses, on=["setting_id", "frame"]).merge(unexpected, left_on="setting_id", right_on="id")
    table = table.assign(run=[Path(r).name for r in table["recording"]]).sort_values(["run", "frame"])
    windows = label_scores(table[["run", "frame", "misbehaviour", "loss"]].reset_index(drop=True), filter_k=filter_k)
    roc, prc = auc_scores(windows)
    anomalous = int((windows["kind"] == "anomalous").sum())
    return {"budget": f"{name} (the study's, for reference)", "train batches": "", "training s": "",
            "members from cache": "", "scoring s": "",
            "filter k": filter_k, "strict AUC-ROC": round(float(roc), 3), "strict AUC-PRC": round(float(prc), 3),
            "anomalous / windows": f"{anomalous} / {len(windows)}"}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", type=Path, required=True, help="A finished study folder (grid simulated).")
    ap.add_argument("--model", default="dave2", help="Driving model whose ensemble and runs are measured.")
    ap.add_argument("--budgets", default="5x2x2000,5x1x2000,5x1x1000,3x2x2000",
                    help="Comma-separated MEMBERSxEPOCHSxSAMPLES budgets.")
    ap.add_argument("--reference", default="MCDROPOUT,LSTM,SAE",
                    help="Monitors the study already scored, evaluated on the same runs (comma-separated).")
    args = ap.parse_args(argv)
    runs, frames = study_runs(args.study, args.model)
    rows = [reference(args.study, args.model, name, runs, frames) for name in args.reference.split(",") if name]
    with tempfile.TemporaryDirectory() as cache:
        os.environ["SELFORACLE_CACHE"] = cache
        for budget in args.budgets.split(","):
            rows.append(measure(args.study, args.model, budget, runs, frames))
            print(rows[-1], flush=True)
    publish("ensemble-budget", "Deep ensemble: training budget against prediction quality",
            f"python -m benchmarks.ensemble_budget --study {args.study} --model {args.model} --budgets {args.budgets}",
            f"The ensemble of `{args.model}` trained at each budget (members x epochs x samples per epoch), scored "
            f"at stride 60 on its {int((runs['condition'] != 'nominal').sum())} unexpected-condition runs of "
            f"`{args.study.name}`; strict-protocol AUCs. Training and scoring are wall seconds on the idle "
            "2-core machine (training on both threads, scoring on one). Members are cached by seed and budget, so a "
            "budget that shares them with an earlier row (3x2x2000 takes the first three of 5x2x2000) trains "
            "none: `members from cache`.", list(rows[0]), [list(r.values()) for r in rows])

if __name__ == "__main__":
    main()
