"""Time the offline evaluation on a study-sized scores table (72 runs x 3000 frames, ~1% misbehaviour frames).

Usage: .venv/bin/python benchmarks/bench_evaluation.py [--runs 72] [--frames 3000]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd


def make_scores(runs: int, frames: int, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    parts = []
    for r in range(runs):
        m = np.zeros(frames, dtype=int)
        for start in rng.choice(frames - 20, size=frames // 400, replace=False):
            m[start : start + rng.integers(1, 15)] = 1
        loss = rng.gamma(2.0, 0.01, frames)
        loss[:5] = np.nan
        parts.append(pd.DataFrame({"run": f"run{r}", "frame": np.arange(frames), "misbehaviour": m, "loss": loss}))
    return pd.concat(parts, ignore_index=True)


def timed(label: str, fn):
    t0 = time.perf_counter()
    out = fn()
    print(f"{label}: {time.perf_counter() - t0:.3f} s")
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=72)
    ap.add_argument("--frames", type=int, default=3000)
    args = ap.parse_args()
    from selforacle.evaluation.metrics import evaluate_grid, evaluate_scores
    from selforacle.evaluation.scores_io import read_scores
    from selforacle.evaluation.store import ResultsStore

    timed("import sklearn.metrics (once per process)", lambda: __import__("sklearn.metrics"))
    df = make_scores(args.runs, args.frames)
    print(f"{len(df)} frames in {args.runs} runs")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "SCORES.csv"
        df.to_csv(path, index=False)
        timed("read_scores (CSV parse + validation)", lambda: read_scores(path))
        metrics, windows = timed("evaluate_scores at one theta", lambda: evaluate_scores(df, 0.05))
        print(f"  {metrics['anomalous_windows']} anomalous, {metrics['normal_windows']} normal windows")
        thetas = np.quantile(df["loss"].dropna(), np.linspace(0.5, 0.999, 200))
        grid = timed("evaluate_grid 200 thetas x 10 reactions x 3 filter k (6000 points)",
                     lambda: evaluate_grid(df, thetas, reactions=range(10, 101, 10), filter_ks=[1, 5, 10]))
        assert len(grid) == 6000
        with ResultsStore(Path(tmp) / "r.db") as store:
            def put_all():
                for r in range(args.runs):
                    sid = store.put_setting("m", "t", "c", r)
                    rows = df[df["run"] == f"run{r}"]
                    with store.transaction():
                        store.put_frames(sid, rows["frame"], rows["misbehaviour"])
                        store.put_distances(sid, "sae", rows["frame"], rows["loss"])
                        store.mark_done(f"score/{r}")
            timed("store: write frames + distances of all runs (one transaction per run)", put_all)
            back = timed("store: read scores back", lambda: store.scores("sae"))
            assert len(back) == len(df)


if __name__ == "__main__":
    main()
