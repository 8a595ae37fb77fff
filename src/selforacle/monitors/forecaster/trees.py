"""Gradient-boosted trees as plain arrays: a fitted HistGradientBoostingClassifier, stored and evaluated without
scikit-learn objects (so a monitor file holds numbers only and loads without running code).

`TreeArrays.from_sklearn` copies each tree's nodes (feature, threshold, where a missing value goes, children, leaf
values) into one flat set of arrays; `predict_proba` walks all trees at once, one depth level per step, and gives
what the classifier's `predict_proba[:, 1]` gives (a test checks it). Numeric features only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from selforacle.errors import DataError

FIELDS = ("feature", "threshold", "missing_left", "left", "right", "is_leaf", "value")


@dataclass
class TreeArrays:
    """All trees of a binary boosted model in flat node arrays; `roots[j]` is the first node of tree j."""

    feature: np.ndarray  # int64 per node
    threshold: np.ndarray  # float64: x <= threshold goes left
    missing_left: np.ndarray  # bool: NaN goes left
    left: np.ndarray  # int64 global node index
    right: np.ndarray  # int64
    is_leaf: np.ndarray  # bool
    value: np.ndarray  # float64 leaf value (raw, log-odds)
    roots: np.ndarray  # int64
    baseline: float
    n_features: int
    depth: int

    @classmethod
    def from_sklearn(cls, model: Any) -> TreeArrays:
        """Copy a fitted binary `HistGradientBoostingClassifier` (numeric features only) into arrays."""
        if len(getattr(model, "classes_", ())) != 2:
            raise DataError("only a binary HistGradientBoostingClassifier can be stored as tree arrays")
        parts: dict[str, list[np.ndarray]] = {f: [] for f in FIELDS}
        roots, offset, depth = [], 0, 0
        for (tree,) in model._predictors:
            nodes = tree.nodes
            if np.any(nodes["is_categorical"]):
                raise DataError("categorical splits cannot be stored as tree arrays")
            roots.append(offset)
            parts["feature"].append(nodes["feature_idx"].astype(np.int64))
            parts["threshold"].append(nodes["num_threshold"].astype(np.float64))
            parts["missing_left"].append(nodes["missing_go_to_left"].astype(bool))
            parts["left"].append(nodes["left"].astype(np.int64) + offset)
            parts["right"].append(nodes["right"].astype(np.int64) + offset)
            parts["is_leaf"].append(nodes["is_leaf"].astype(bool))
            parts["value"].append(nodes["value"].astype(np.float64))
            depth = max(depth, int(nodes["depth"].max()))
            offset += len(nodes)
        arrays = {f: np.concatenate(v) if v else np.zeros(0) for f, v in parts.items()}
        return cls(**arrays, roots=np.asarray(roots, dtype=np.int64),
                   baseline=float(np.ravel(model._baseline_prediction)[0]), n_features=int(model.n_features_in_),
                   depth=depth)

    def raw(self, X: np.ndarray) -> np.ndarray:
        """Summed leaf values plus the baseline (log-odds) of each row of X."""
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != self.n_features:
            raise DataError(f"expected {self.n_features} features per row, got shape {X.shape}")
        out = np.full(len(X), self.baseline)
        if not len(self.roots) or not len(X):
            return out
        rows = np.arange(len(X))[:, None]
        node = np.broadcast_to(self.roots, (len(X), len(self.roots))).copy()
        for _ in range(self.depth):
            leaf = self.is_leaf[node]
            if leaf.all():
                break
            x = X[rows, self.feature[node]]
            go_left = np.where(np.isnan(x), self.missing_left[node], x <= self.threshold[node])
            node = np.where(leaf, node, np.where(go_left, self.left[node], self.right[node]))
        return out + self.value[node].sum(axis=1)

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """Probability of the positive class of each row."""
        return 1.0 / (1.0 + np.exp(-self.raw(X)))

    def to_state(self) -> dict[str, Any]:
        """Tensors and plain values (loadable with torch.load(weights_only=True))."""
        state: dict[str, Any] = {f: torch.from_numpy(np.ascontiguousarray(getattr(self, f))) for f in FIELDS}
        state.update(roots=torch.from_numpy(self.roots.copy()), baseline=float(self.baseline),
                     n_features=int(self.n_features), depth=int(self.depth))
        return state

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> TreeArrays:
        """Rebuild from `to_state`, checking that every child index points inside the node arrays."""
        arrays = {f: state[f].numpy() for f in FIELDS}
        n = len(arrays["feature"])
        inner = ~arrays["is_leaf"].astype(bool)
        for side in ("left", "right"):
            idx = arrays[side][inner]
            if len(idx) and (idx.min() < 0 or idx.max() >= n):
                raise DataError("tree arrays: a child index points outside the nodes")
        roots = state["roots"].numpy()
        if len(roots) and (roots.min() < 0 or roots.max() >= n):
            raise DataError("tree arrays: a root index points outside the nodes")
        return cls(feature=arrays["feature"].astype(np.int64), threshold=arrays["threshold"].astype(np.float64),
                   missing_left=arrays["missing_left"].astype(bool), left=arrays["left"].astype(np.int64),
                   right=arrays["right"].astype(np.int64), is_leaf=arrays["is_leaf"].astype(bool),
                   value=arrays["value"].astype(np.float64), roots=roots.astype(np.int64),
                   baseline=float(state["baseline"]), n_features=int(state["n_features"]), depth=int(state["depth"]))
