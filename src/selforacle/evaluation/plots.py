"""Plots of the study report (matplotlib, headless): RQ2, filter-k sweep, ROC/PR curves, per-run timelines."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from selforacle.evaluation.metrics import curves  # noqa: E402
from selforacle.fileio import replacing  # noqa: E402
from selforacle.filters import causal_mean  # noqa: E402


def save(fig, path: Path) -> str:
    """Save a figure atomically and close it; returns the file name (for links from the report)."""
    with replacing(path, ".png") as tmp:
        fig.savefig(tmp, dpi=90, bbox_inches="tight")
    plt.close(fig)
    return path.name


def rq2_plot(rq2: pd.DataFrame, path: Path) -> str:
    """AUC-PRC against the reaction period, one panel per protocol (a table without `protocol`: one panel)."""
    parts = list(rq2.groupby("protocol", sort=False)) if "protocol" in rq2 else [("", rq2)]
    fig, axes = plt.subplots(1, len(parts), figsize=(5 * len(parts), 4), squeeze=False)
    for ax, (protocol, part) in zip(axes[0], parts, strict=True):
        for name, rows in part.groupby("monitor", sort=False):
            ax.plot(rows["reaction_s"], rows["auc_prc"].astype(float), marker="o", label=name)
        ax.set_xlabel("reaction period [s]")
        ax.set_ylabel("AUC-PRC")
        ax.set_title(f"{protocol} protocol" if protocol else "unexpected conditions")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle("Misbehaviour prediction capability over time")
    return save(fig, path)


def k_sweep_plot(sweep: pd.DataFrame, path: Path) -> str:
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for name, part in sweep.groupby("monitor", sort=False):
        axes[0].plot(part["filter_k"], part["auc_prc"], marker="o", label=name)
        axes[1].plot(part["filter_k"], part["f1"].astype(float), marker="o", label=name)
    axes[0].set_ylabel("AUC-PRC")
    axes[1].set_ylabel("F1 at epsilon 0.05")
    for ax in axes:
        ax.set_xlabel("filter k [frames]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Time-aware filter: moving-average length")
    return save(fig, path)


def curves_plot(windows: dict[str, pd.DataFrame], path: Path) -> str:
    """ROC and PR curves from the window scores (anomalous = 1) of each monitor."""
    fig, (roc_ax, pr_ax) = plt.subplots(1, 2, figsize=(10, 4))
    for name, w in windows.items():
        roc, pr = curves(w)
        if roc.empty:
            continue
        roc_ax.plot(roc["fpr"], roc["tpr"], label=name)
        pr_ax.plot(pr["recall"], pr["precision"], label=name)
    roc_ax.plot([0, 1], [0, 1], color="grey", ls=":")
    roc_ax.set(xlabel="false positive rate", ylabel="true positive rate", title="ROC (windows)")
    pr_ax.set(xlabel="recall", ylabel="precision", title="Precision-recall (windows)")
    for ax in (roc_ax, pr_ax):
        ax.grid(alpha=0.3)
    if roc_ax.get_legend_handles_labels()[0]:
        roc_ax.legend(fontsize=8)
    return save(fig, path)


def timeline_plot(run_label: str, truth: pd.DataFrame, series: dict[str, tuple[np.ndarray, float, int]],
                  fps: float, path: Path) -> str:
    """Figure 1 of the paper for one run: filtered error / theta per monitor, condition intensity, misbehaviours.

    `series` maps monitor name -> (per-frame loss, theta at epsilon 0.05, filter k).
    """
    t = np.arange(len(truth)) / fps
    fig, ax = plt.subplots(figsize=(10, 3.6))
    for name, (loss, theta, k) in series.items():
        ax.plot(t, causal_mean(loss, k) / theta, lw=1.2, label=f"{name} (k={k})")
    ax.axhline(1.0, color="r", ls="--", lw=1, label="threshold (epsilon 0.05)")
    mis = truth["misbehaviour"].to_numpy() > 0
    ymax = ax.get_ylim()[1]
    ax.fill_between(t, 0, ymax, where=mis, color="red", alpha=0.25, step="mid", label="misbehaviour")
    ax.set_ylim(0, ymax)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("filtered error / theta")
    if "intensity" in truth:
        twin = ax.twinx()
        twin.plot(t, truth["intensity"].to_numpy(dtype=float), color="grey", lw=1, ls=":")
        twin.set_ylabel("condition intensity", color="grey")
        twin.set_ylim(0, 1.05)
    ax.set_title(run_label)
    ax.legend(fontsize=7, loc="upper left", ncol=2)
    return save(fig, path)
