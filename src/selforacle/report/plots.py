"""Plots of the study report (matplotlib, headless), drawn from stored results: RQ2, filter-k sweep, ROC/PR curves
with the chance line, RQ1 bars per condition and per misbehaviour type, per-run timelines, the closed loop.

Every figure is saved twice, as PNG at `DPI` and as SVG, with its legend outside the axes so that it hides no data.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from selforacle.fileio import replacing  # noqa: E402
from selforacle.filters import causal_mean  # noqa: E402

#: Resolution of the PNG figures.
DPI = 150


def save(fig, path: Path) -> str:
    """Save a figure atomically as PNG (`path`) and SVG (same stem) and close it; returns the PNG's file name."""
    path = Path(path).with_suffix(".png")
    with replacing(path, ".png") as tmp:
        fig.savefig(tmp, dpi=DPI, bbox_inches="tight")
    with replacing(path.with_suffix(".svg"), ".svg") as tmp:
        fig.savefig(tmp, format="svg", bbox_inches="tight")
    plt.close(fig)
    return path.name


def legend_right(ax, **kwargs) -> None:
    """The axes' legend to the right of them, outside the data."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, **kwargs)


def legend_below(fig, axes: Sequence) -> None:
    """One legend for several panels (their labels, once each) centred below the figure."""
    handles, labels = {}, []
    for ax in axes:
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            if label not in handles:
                handles[label] = h
                labels.append(label)
    if labels:
        fig.legend([handles[x] for x in labels], labels, fontsize=8, loc="upper center",
                   bbox_to_anchor=(0.5, 0.0), ncol=min(4, len(labels)))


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
    fig.suptitle("Misbehaviour prediction capability over time")
    fig.tight_layout()
    legend_below(fig, axes[0])
    return save(fig, path)


def k_sweep_plot(sweep: pd.DataFrame, path: Path) -> str:
    """AUC-PRC and F1 at epsilon 0.05 against the filter length k."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for name, part in sweep.groupby("monitor", sort=False):
        axes[0].plot(part["filter_k"], part["auc_prc"].astype(float), marker="o", label=name)
        axes[1].plot(part["filter_k"], part["f1"].astype(float), marker="o", label=name)
    axes[0].set_ylabel("AUC-PRC")
    axes[1].set_ylabel("F1 at epsilon 0.05")
    for ax in axes:
        ax.set_xlabel("filter k [frames]")
        ax.grid(alpha=0.3)
    fig.suptitle("Time-aware filter: moving-average length")
    fig.tight_layout()
    legend_below(fig, axes)
    return save(fig, path)


def curves_plot(points: pd.DataFrame, chance: Mapping[str, float], path: Path) -> str:
    """ROC and PR curves (stored points: monitor, curve 'roc'/'pr', x, y) with the chance lines: the diagonal and,
    on the PR panel, the anomalous windows' share (one dotted line per distinct share)."""
    fig, (roc_ax, pr_ax) = plt.subplots(1, 2, figsize=(10, 4))
    for name, part in points.groupby("monitor", sort=False):
        roc, pr = part[part["curve"] == "roc"], part[part["curve"] == "pr"]
        line, = roc_ax.plot(roc["x"], roc["y"], label=name)
        pr_ax.plot(pr["x"], pr["y"], color=line.get_color(), label=name)
    roc_ax.plot([0, 1], [0, 1], color="grey", ls=":", label="chance")
    for i, share in enumerate(sorted({round(v, 6) for v in chance.values()})):
        pr_ax.axhline(share, color="grey", ls=":", lw=1.2, label="chance (anomalous share)" if i == 0 else None)
    roc_ax.set(xlabel="false positive rate", ylabel="true positive rate", title="ROC (windows)")
    pr_ax.set(xlabel="recall", ylabel="precision", title="Precision-recall (windows)", ylim=(0, 1.02))
    for ax in (roc_ax, pr_ax):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    legend_right(pr_ax)
    return save(fig, path)


def grouped_bars(table: pd.DataFrame, group: str, value: str, path: Path, *, title: str, ylabel: str,
                 chance: str | None = None) -> str:
    """Bars of `value` per `group` (x) and monitor (colour); with `chance`, a short dotted line per group at that
    column's value (the chance level of the group)."""
    groups = list(dict.fromkeys(table[group]))
    monitors = list(dict.fromkeys(table["monitor"]))
    width = 0.8 / max(1, len(monitors))
    fig, ax = plt.subplots(figsize=(min(14.0, max(6.0, 0.18 * len(groups) * len(monitors) + 3)), 4))
    x = np.arange(len(groups))
    defined = np.zeros(len(groups), dtype=bool)
    for i, name in enumerate(monitors):
        rows = table[table["monitor"] == name].set_index(group)
        vals = np.array([pd.to_numeric(rows[value].get(g), errors="coerce") if g in rows.index else np.nan
                         for g in groups], dtype=np.float64)
        defined |= np.isfinite(vals)
        ax.bar(x + (i - (len(monitors) - 1) / 2) * width, vals, width, label=name)
    for j in np.flatnonzero(~defined):
        ax.text(x[j], 0.02, "n.a.", ha="center", va="bottom", fontsize=8, color="grey")
    if chance is not None:
        level = table.groupby(group, sort=False)[chance].first()
        for j, g in enumerate(groups):
            if pd.notna(level.get(g)):
                ax.hlines(float(level[g]), j - 0.45, j + 0.45, colors="black", linestyles=":",
                          label="chance (anomalous share)" if j == 0 else None)
    ax.set_xticks(x, groups, rotation=20 if len(groups) > 4 else 0)
    ax.set(ylabel=ylabel, title=title, ylim=(0, 1.02))
    ax.grid(alpha=0.3, axis="y")
    legend_right(ax)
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
        twin.plot(t, truth["intensity"].to_numpy(dtype=float), color="grey", lw=1, ls=":",
                  label="condition intensity")
        twin.set_ylabel("condition intensity", color="grey")
        twin.set_ylim(0, 1.05)
        handles, labels = ax.get_legend_handles_labels()
        h2, l2 = twin.get_legend_handles_labels()
        ax.legend(handles + h2, labels + l2, fontsize=7, loc="upper left", bbox_to_anchor=(1.08, 1.0),
                  borderaxespad=0.0)
    else:
        legend_right(ax)
    ax.set_title(run_label)
    return save(fig, path)


def tradeoff_plot(points: pd.DataFrame, path: Path) -> str:
    """Share of misbehaviours prevented against false healing per 10 minutes, one line per monitor."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for (action, monitor), part in points.groupby(["action", "monitor"], sort=False):
        part = part.sort_values("epsilon")
        ax.plot(part["false_per_10min"], 100 * part["prevented"], marker="o", label=f"{monitor} ({action})")
        for r in part.itertuples(index=False):
            ax.annotate(f"eps {r.epsilon:g}", (r.false_per_10min, 100 * r.prevented), fontsize=7)
    ax.set_xlabel("false healing per 10 min of nominal driving")
    ax.set_ylabel("misbehaviours prevented [%]")
    ax.grid(alpha=0.3)
    legend_right(ax)
    return save(fig, path)


#: Monitors drawn on the safety-cost plot beside the references (the rest are in its CSV).
SAFETY_COST_MONITORS = 5
#: Distinct colours of the safety-cost plot's monitors and references (tab10 without its grey, which is the
#: intensity oracle's).
SAFETY_COST_PALETTE = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
                       "tab:olive", "tab:cyan", "black")


def safety_cost_monitors(estimated: pd.DataFrame, driven: pd.DataFrame,
                         limit: int = SAFETY_COST_MONITORS) -> list[str]:
    """The monitors the safety-cost plot draws: those with driven points first, then the largest margin of the
    prevented share over the handed-over share at any epsilon, at most `limit`."""
    curves = estimated[estimated["epsilon"].notna()]
    margin = (curves["prevented"] - curves["handover_share"]).groupby(curves["monitor"], sort=False).max()
    driven_first = [str(m) for m in dict.fromkeys(driven["monitor"]) if m in margin.index]
    rest = [str(m) for m in margin.sort_values(ascending=False, kind="stable").index if str(m) not in driven_first]
    return (driven_first + rest)[:limit]


def safety_cost_plot(estimated: pd.DataFrame, driven: pd.DataFrame, path: Path) -> str:
    """Share of misbehaviours prevented against the handover share: one line per monitor over its epsilons
    (estimated, from the open-loop scores) for at most `SAFETY_COST_MONITORS` monitors (`safety_cost_monitors`),
    the references as stars, the intensity oracle's levels as a dashed line, driven points as hollow markers
    beside them, each monitor and reference in its own colour."""
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    colours: dict[str, str] = {}
    palette = iter(SAFETY_COST_PALETTE)
    levels = estimated["level"].notna() if "level" in estimated else pd.Series(False, index=estimated.index)
    graded = estimated[levels].sort_values("handover_share")
    if len(graded):
        ax.plot(100 * graded["handover_share"], 100 * graded["prevented"], ls="--", color="grey", marker=".",
                label=f"{graded['monitor'].iloc[0]} (estimated; intensity levels)")
        for r in graded.itertuples(index=False):
            ax.annotate(f">{r.level:g}", (100 * r.handover_share, 100 * r.prevented), fontsize=6, color="grey")
    estimated = estimated[~levels]
    refs = estimated["epsilon"].isna() if len(estimated) else pd.Series(dtype=bool)
    shown = safety_cost_monitors(estimated, driven)
    for monitor in shown:
        part = estimated[~refs & (estimated["monitor"] == monitor)].sort_values("handover_share")
        colours[monitor] = next(palette)
        ax.plot(100 * part["handover_share"], 100 * part["prevented"], marker="o", ms=4, color=colours[monitor],
                label=f"{monitor} (estimated)")
        for r in part.itertuples(index=False):
            ax.annotate(f"{r.epsilon:g}", (100 * r.handover_share, 100 * r.prevented), fontsize=6,
                        color=colours[monitor])
    for r in estimated[refs].itertuples(index=False):
        colours[str(r.monitor)] = next(palette)
        ax.plot([100 * r.handover_share], [100 * r.prevented], marker="*", ms=12, ls="", color=colours[str(r.monitor)],
                label=f"{r.monitor} (estimated)")
    hidden = set(estimated["monitor"].astype(str)) - set(colours)  # in the CSV only
    for r in driven[~driven["monitor"].astype(str).isin(hidden)].itertuples(index=False):
        ax.plot([100 * r.handover_share], [100 * r.prevented], marker="D", ms=7, ls="", mfc="none",
                color=colours.get(str(r.monitor), "black"), label=f"{r.monitor}, eps {r.epsilon:g} (driven)")
    ax.set_xlabel("unexpected-condition driving handed over to the fallback [%]")
    ax.set_ylabel("misbehaviours prevented [%]")
    ax.set_xlim(-2, 102)
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    legend_right(ax)
    return save(fig, path)


def learning_curve_plot(curve: pd.DataFrame, path: Path) -> str:
    """The forecaster's fresh-road AUC-PRC against the number of training tracks: the point, its run-level
    interval (bars) and its road-level interval (the shaded band)."""
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    x = curve["training_tracks"].astype(float).to_numpy()
    y = curve["auc_prc"].astype(float).to_numpy()
    lo, hi = (curve[c].astype(float).to_numpy() for c in ("auc_prc_lo", "auc_prc_hi"))
    ax.errorbar(x, y, yerr=[np.nan_to_num(y - lo), np.nan_to_num(hi - y)], marker="o", capsize=4,
                label="AUC-PRC, run-level 95% CI")
    road_lo, road_hi = (curve[c].astype(float).to_numpy() for c in ("auc_prc_road_lo", "auc_prc_road_hi"))
    if np.isfinite(road_lo).any():
        ax.fill_between(x, road_lo, road_hi, alpha=0.2, label="road-level 95% CI")
    ax.set_xticks(x)
    ax.set_xlabel("training tracks")
    ax.set_ylabel("AUC-PRC on the fresh roads")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.set_title("Forecaster: fresh-road AUC-PRC by training tracks")
    legend_right(ax)
    return save(fig, path)
