"""Time the three protocols and their bootstrap intervals on a synthetic window table of study size.

A full study has ~300k frames per monitor, about 10k scored windows. This builds 10k windows in 72 runs (3% of
them anomalous, scores drifting up within each run as a condition would) and 1.5k normal windows in 12 nominal
runs, then times one AUC per protocol, the paper sweep's points, and `protocol_cells` (the report's Table 1 cells:
all three protocols at two epsilons with 95% intervals from `RESAMPLES` resamples of the runs).

Usage: .venv/bin/python benchmarks/bench_protocols.py [--windows 10000] [--runs 72] [--resamples 300]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd


def make_windows(n: int, runs: int, *, anomalous: float, prefix: str, seed: int) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    per = n // runs
    run = np.repeat([f"{prefix}{r}" for r in range(runs)], per)
    first = np.tile(np.arange(per) * 30, runs) + rng.integers(0, 2, runs * per).cumsum()  # mostly adjacent
    drift = np.tile(np.linspace(0, 1, per), runs)
    kind = np.where(rng.random(runs * per) < anomalous, "anomalous", "normal")
    score = rng.gamma(2.0, 0.01, runs * per) * (1 + 2 * drift) + 0.01 * (kind == "anomalous")
    return pd.DataFrame({"run": run, "kind": kind, "first_pos": first, "last_pos": first + 29,
                         "first_frame": first, "last_frame": first + 29, "score": score})


def timed(label: str, fn, repeat: int = 1):
    """Wall and CPU seconds per call (CPU time is what the process used, less affected by a shared machine)."""
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(repeat):
        out = fn()
    wall, cpu = (time.perf_counter() - t0) / repeat, (time.process_time() - c0) / repeat
    print(f"{label}: {wall:.4f} s wall, {cpu:.4f} s CPU")
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--windows", type=int, default=10000)
    ap.add_argument("--runs", type=int, default=72)
    ap.add_argument("--resamples", type=int, default=300)
    args = ap.parse_args()

    import selforacle.evaluation.bootstrap as bootstrap
    from selforacle.evaluation.metrics import auc_scores
    from selforacle.evaluation.protocol_tables import protocol_cells
    from selforacle.evaluation.protocols import paper_aucs, protocol_aucs, protocol_table

    bootstrap.RESAMPLES = args.resamples
    bootstrap.bootstrap_ci.__kwdefaults__["resamples"] = args.resamples
    u = make_windows(args.windows, args.runs, anomalous=0.03, prefix="run", seed=0)
    n = make_windows(args.windows * 3 // 20, 12, anomalous=0.0, prefix="nom", seed=1)
    print(f"{len(u)} windows in {args.runs} runs ({int((u['kind'] == 'anomalous').sum())} anomalous), "
          f"{len(n)} nominal windows in 12 runs; {args.resamples} resamples")
    timed("strict AUCs (auc_scores)", lambda: auc_scores(u), 20)
    timed("paper AUCs (sweep of len/20 thresholds)", lambda: paper_aucs(u), 20)
    table = protocol_table("nominal", u, n)
    timed("nominal AUCs", lambda: protocol_aucs("nominal", table), 20)
    cells = timed("protocol_cells: 3 protocols x 2 epsilons + bootstrap intervals",
                  lambda: protocol_cells(u, n, {0.05: 0.05, 0.01: 0.07}))
    for p in ("strict", "paper", "nominal"):
        print(f"  {p}: AUC-ROC {cells[f'{p}/auc_roc']:.3f} [{cells[f'{p}/auc_roc_lo']:.3f}, "
              f"{cells[f'{p}/auc_roc_hi']:.3f}], AUC-PRC {cells[f'{p}/auc_prc']:.3f} "
              f"[{cells[f'{p}/auc_prc_lo']:.3f}, {cells[f'{p}/auc_prc_hi']:.3f}]")


if __name__ == "__main__":
    main()
