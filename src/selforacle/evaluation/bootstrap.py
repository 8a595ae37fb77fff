"""Percentile bootstrap over groups: which items a resample holds, and the confidence interval of any statistic of
them. The report resamples runs (`bootstrap_ci`) and, for its road-level intervals, tracks (`cluster_bootstrap_ci`).

Runs, not windows, are resampled because windows of one run are correlated (one condition, one driving model);
tracks, not runs, for the road-level interval because runs on one road share its curves and scenery.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd

#: Resamples the report draws per interval (a 95% percentile interval is stable to ~0.01 with a few hundred).
RESAMPLES = 300
#: Fewest distinct clusters (tracks) a cluster interval needs: with one, every resample is the sample.
MIN_CLUSTERS = 2

Statistic = Callable[[np.ndarray], Sequence[float | None]]
Interval = tuple[float, float]


def group_members(labels: Sequence | np.ndarray) -> list[np.ndarray]:
    """Item indices of each distinct label, the labels in order of first appearance."""
    codes, _ = pd.factorize(np.asarray(labels, dtype=object))
    if len(codes) == 0:
        return []
    order = np.argsort(codes, kind="stable")
    bounds = np.searchsorted(codes[order], np.arange(codes.max() + 2))
    return [order[bounds[g]:bounds[g + 1]] for g in range(codes.max() + 1)]


def resample_items(members: Sequence[np.ndarray], drawn: np.ndarray) -> np.ndarray:
    """Item indices of a resample of groups: every item of each drawn group, once per time it was drawn."""
    return np.concatenate([members[g] for g in drawn]) if len(drawn) else np.empty(0, dtype=np.int64)


def _check(resamples: int, level: float) -> None:
    if resamples < 1 or not 0 < level < 1:
        raise ValueError("need resamples >= 1 and 0 < level < 1")


def _intervals(members: Sequence[np.ndarray], pools: Sequence[np.ndarray], statistic: Statistic, *,
               resamples: int, level: float, seed: int) -> list[Interval | None]:
    """Percentile intervals of `statistic` over resamples that redraw each pool of groups with replacement."""
    rng = np.random.default_rng(seed)
    values: list[list[float]] = []
    for _ in range(resamples):
        drawn = np.concatenate([pool[rng.integers(0, len(pool), len(pool))] for pool in pools])
        result = statistic(resample_items(members, drawn))
        if not values:
            values = [[] for _ in result]
        for slot, v in zip(values, result, strict=True):
            if v is not None and not np.isnan(v):
                slot.append(float(v))
    tail = (1 - level) / 2
    return [(float(np.quantile(v, tail)), float(np.quantile(v, 1 - tail))) if v else None for v in values]


def bootstrap_ci(
    groups: Sequence | np.ndarray,
    statistic: Statistic,
    *,
    strata: Sequence | np.ndarray | None = None,
    resamples: int = RESAMPLES,
    level: float = 0.95,
    seed: int = 0,
) -> list[Interval | None]:
    """Percentile intervals of each value `statistic(indices)` returns, over resamples of the groups.

    groups: one label per item (e.g. the run of each window). Each resample draws, with replacement, as many
    groups as there are (per stratum, when `strata` gives one label per item, constant within a group) and passes
    the indices of their items (a group drawn twice appears twice) to `statistic`, which returns a tuple of values
    (None where undefined). Returns one (low, high) per value, None where no resample defined it.
    """
    _check(resamples, level)
    members = group_members(groups)
    if not members:
        return []
    first_item = np.array([m[0] for m in members])
    stratum = pd.factorize(np.asarray(strata, dtype=object)[first_item])[0] if strata is not None \
        else np.zeros(len(members), dtype=np.int64)
    pools = [np.flatnonzero(stratum == s) for s in range(stratum.max() + 1)]
    return _intervals(members, pools, statistic, resamples=resamples, level=level, seed=seed)


def cluster_bootstrap_ci(
    clusters: Sequence | np.ndarray,
    statistic: Statistic,
    *,
    resamples: int = RESAMPLES,
    level: float = 0.95,
    seed: int = 0,
) -> list[Interval | None]:
    """Percentile intervals over resamples of whole clusters (the report's road-level interval: the track of each
    item), each drawn cluster's items taken as many times as it was drawn; all None under `MIN_CLUSTERS` clusters.

    clusters: one label per item. A resample draws, with replacement, as many clusters as there are, unstratified
    (a track carries all its runs, nominal and unexpected), and passes their items' indices to `statistic`.
    """
    _check(resamples, level)
    members = group_members(clusters)
    if not members:
        return []
    if len(members) < MIN_CLUSTERS:
        return [None] * len(statistic(resample_items(members, np.arange(len(members)))))
    return _intervals(members, [np.arange(len(members))], statistic, resamples=resamples, level=level, seed=seed)
