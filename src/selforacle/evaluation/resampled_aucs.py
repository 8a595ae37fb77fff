"""A protocol's AUCs of many bootstrap resamples of one window table, from one sort of the table.

A resample holds each window as many times as its run (or track) was drawn. Sorting the resample orders its
windows as the sorted table does, so the counts at or above any score are the table's sorted counts weighted by
how often each window was drawn. `ResampledAUCs` computes them with cumulative sums instead of a sort per
resample, then applies the same formulas as `auc_arrays` and `paper_auc_arrays`: the values are equal bit for bit
(tested), and the report's intervals with them.
"""

from __future__ import annotations

import numpy as np

from selforacle.evaluation.metrics import aucs_from_cumulative
from selforacle.evaluation.protocols import PAPER_SAMPLING, paper_aucs_of_points, paper_points


class _Class:
    """The sorted scores of a subset of windows (one class, or the suppression pairs) and their table positions."""

    def __init__(self, values: np.ndarray, items: np.ndarray) -> None:
        order = np.argsort(values, kind="stable")
        self.values, self.items = values[order], items[order]

    def at_or_above(self, weights: np.ndarray, thetas: np.ndarray) -> np.ndarray:
        """The drawn windows of this subset scoring >= each theta (`selforacle.alarms.count_alarms`' rule)."""
        cumulative = np.concatenate([[0], np.cumsum(weights[self.items])])
        return cumulative[-1] - cumulative[np.searchsorted(self.values, thetas, side="left")]


class ResampledAUCs:
    """(AUC-ROC, AUC-PRC) under `protocol` of the windows at given indices (repeats allowed) of a table with
    `score`, `anomalous` and, for the paper protocol, the suppressing scores `prev`: a `bootstrap_ci` statistic
    equal to `protocol_auc_arrays(protocol, score[i], anomalous[i], prev[i])`."""

    def __init__(self, protocol: str, score: np.ndarray, anomalous: np.ndarray, prev: np.ndarray) -> None:
        self.paper = protocol == "paper"
        self.score = np.asarray(score, dtype=np.float64)
        self.anomalous = np.asarray(anomalous, dtype=bool)
        self.n = len(self.score)
        # highest score first, and the last position of each distinct score (the strict curves' points)
        self.descending = np.argsort(-self.score, kind="stable")
        s = self.score[self.descending]
        self.last = np.flatnonzero(np.concatenate([s[1:] != s[:-1], [True]])) if self.n else np.zeros(0, int)
        self.hits = self.anomalous[self.descending]
        self.ascending = np.argsort(self.score, kind="stable")
        items = np.arange(self.n)
        prev = np.asarray(prev, dtype=np.float64)
        has_prev = ~self.anomalous & ~np.isnan(prev)
        self.classes = {"anomalous": _Class(self.score[self.anomalous], items[self.anomalous]),
                        "normal": _Class(self.score[~self.anomalous], items[~self.anomalous]),
                        "pair": _Class(np.minimum(self.score[has_prev], prev[has_prev]), items[has_prev])}

    def __call__(self, indices: np.ndarray) -> tuple[float | None, float | None]:
        weights = np.bincount(np.asarray(indices, dtype=np.int64), minlength=self.n)
        return self._paper(weights) if self.paper else self._strict(weights)

    def _strict(self, weights: np.ndarray) -> tuple[float | None, float | None]:
        w = weights[self.descending]
        total, positives = int(w.sum()), int(w[self.hits].sum())
        if total == 0 or positives in (0, total):
            return None, None
        drawn = np.cumsum(w)[self.last]
        present = np.diff(np.concatenate([[0], drawn])) > 0  # the distinct scores the resample holds
        tps = np.cumsum(np.where(self.hits, w, 0))[self.last][present].astype(np.float64)
        return aucs_from_cumulative(tps, drawn[present] - tps, positives, total)

    def _paper(self, weights: np.ndarray) -> tuple[float | None, float | None]:
        total = int(weights.sum())
        positives = int(weights[self.anomalous].sum())
        if total <= PAPER_SAMPLING or positives in (0, total):
            return None, None
        # every PAPER_SAMPLING-th score of the sorted resample: the window whose copies hold that position
        cumulative = np.cumsum(weights[self.ascending])
        thetas = self.score[self.ascending][np.searchsorted(cumulative, np.arange(0, total, PAPER_SAMPLING),
                                                            side="right")]
        tp = self.classes["anomalous"].at_or_above(weights, thetas)
        alarmed = self.classes["normal"].at_or_above(weights, thetas)
        suppressed = self.classes["pair"].at_or_above(weights, thetas)
        counts = {"tp": tp, "fn": positives - tp, "fp": alarmed - suppressed, "tn": (total - positives) - alarmed}
        return paper_aucs_of_points(paper_points(thetas, counts))
