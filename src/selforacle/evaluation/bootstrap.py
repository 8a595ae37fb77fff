"""Percentile bootstrap over groups (the report resamples runs): which items a resample holds, and the confidence
interval of any statistic of them.

Runs, not windows, are resampled because windows of one run are correlated (one condition, one driving model).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd

#: Resamples the report draws per interval (a 95% percentile interval is stable to ~0.01 with a few hundred).
RESAMPLES = 300


def bootstrap_ci(
    groups: Sequence | np.ndarray,
    statistic: Callable[[np.ndarray], Sequence[float | None]],
    *,
    strata: Sequence | np.ndarray | None = None,
    resamples: int = RESAMPLES,
    level: float = 0.95,
    seed: int = 0,
) -> list[tuple[float, float] | None]:
    """Percentile intervals of each value `statistic(indices)` returns, over resamples of the groups.

    groups: one label per item (e.g. the run of each window). Each resample draws, with replacement, as many
    groups as there are (per stratum, when `strata` gives one label per item, constant within a group) and passes
    the indices of their items (a group drawn twice appears twice) to `statistic`, which returns a tuple of values
    (None where undefined). Returns one (low, high) per value, None where no resample defined it.
    """
    if resamples < 1 or not 0 < level < 1:
        raise ValueError("need resamples >= 1 and 0 < level < 1")
    codes, _ = pd.factorize(np.asarray(groups, dtype=object))
    if len(codes) == 0:
        return []
    order = np.argsort(codes, kind="stable")
    bounds = np.searchsorted(codes[order], np.arange(codes.max() + 2))
    members = [order[bounds[g]:bounds[g + 1]] for g in range(codes.max() + 1)]
    first_item = order[bounds[:-1]]
    stratum = pd.factorize(np.asarray(strata, dtype=object)[first_item])[0] if strata is not None \
        else np.zeros(len(members), dtype=np.int64)
    pools = [np.flatnonzero(stratum == s) for s in range(stratum.max() + 1)]
    rng = np.random.default_rng(seed)
    values: list[list[float]] = []
    for _ in range(resamples):
        drawn = np.concatenate([pool[rng.integers(0, len(pool), len(pool))] for pool in pools])
        result = statistic(np.concatenate([members[g] for g in drawn]))
        if not values:
            values = [[] for _ in result]
        for slot, v in zip(values, result, strict=True):
            if v is not None and not np.isnan(v):
                slot.append(float(v))
    tail = (1 - level) / 2
    return [(float(np.quantile(v, tail)), float(np.quantile(v, 1 - tail))) if v else None for v in values]
