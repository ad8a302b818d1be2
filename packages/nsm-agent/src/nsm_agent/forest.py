"""Few-row prediction of a fitted scikit-learn histogram gradient-boosting model, all trees at once.

The agent asks its gradient-boosted models (perception's three regressors, each sub-step's
termination classifier) about a handful of rows per control step. scikit-learn's
``predict`` walks the trees one by one from Python (``_predict_iterations``: one Cython call
with an OpenMP region per tree, plus input validation per call): for 3-5 rows that loop was
two thirds of the agent's step (profiled: 92 000 tree calls in 190 steps). Treelite or ONNX
Runtime would compile the forest, but they compare in float32 or add a native dependency
for what is a few numpy gathers; this module walks every tree of the model level by level
in one vectorised pass and sums the leaves in the order scikit-learn does, so its output is
bit-for-bit scikit-learn's (checked in the tests against ``predict``/``predict_proba``).

Numerical splits only (the agent's models have no categorical features); a model with a
categorical split is refused with :class:`UnsupportedForestError`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["CompiledForest", "UnsupportedForestError"]


class UnsupportedForestError(ValueError):
    """A gradient-boosting model this module cannot evaluate (categorical splits, unfitted)."""


class CompiledForest:
    """The trees of one fitted ``HistGradientBoostingRegressor``/``Classifier`` as flat arrays.

    :meth:`predict` and :meth:`predict_proba` return what the estimator's own methods return
    for the same rows (the estimator's loss maps the raw sums, as in scikit-learn).
    """

    def __init__(self, estimator: Any):
        predictors = getattr(estimator, "_predictors", None)
        if not predictors:
            raise UnsupportedForestError(f"{type(estimator).__name__} is not fitted (no trees)")
        self.estimator = estimator
        self.n_features = int(estimator.n_features_in_)
        self.per_iteration = len(predictors[0])
        nodes = [tree.nodes for iteration in predictors for tree in iteration]
        if any(n["is_categorical"].any() for n in nodes):
            raise UnsupportedForestError("the model has categorical splits; predict with scikit-learn instead")
        offsets = np.cumsum([0] + [len(n) for n in nodes[:-1]])
        flat = np.concatenate(nodes)
        self.roots = offsets.astype(np.intp)
        tree_of_node = np.repeat(offsets, [len(n) for n in nodes])
        leaf = flat["is_leaf"].astype(bool)
        own = np.arange(len(flat), dtype=np.intp)
        # a leaf points to itself, so rows that reached one stay there while deeper trees go on
        self.left = np.where(leaf, own, tree_of_node + flat["left"]).astype(np.intp)
        self.right = np.where(leaf, own, tree_of_node + flat["right"]).astype(np.intp)
        self.feature = np.where(leaf, 0, flat["feature_idx"]).astype(np.intp)
        self.threshold = flat["num_threshold"].astype(np.float64)
        self.missing_left = flat["missing_go_to_left"].astype(bool)
        self.value = flat["value"].astype(np.float64)
        self.depth = int(max(n["depth"].max() for n in nodes))
        self.baseline = np.asarray(estimator._baseline_prediction, dtype=np.float64).reshape(-1)

    def raw_predict(self, X: np.ndarray) -> np.ndarray:
        """The sum of the leaves per row and tree column, shape ``(n_rows, trees per iteration)``."""
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != self.n_features:
            raise ValueError(f"expected rows of {self.n_features} features, got an array of shape {X.shape}")
        n = len(X)
        flat_x = X.ravel()
        row_base = (np.arange(n, dtype=np.intp) * self.n_features)[:, None]
        node = np.broadcast_to(self.roots, (n, len(self.roots))).copy()
        for _ in range(self.depth):
            x = flat_x[row_base + self.feature[node]]
            # as scikit-learn's _predict_one_from_raw_data: NaN follows missing_go_to_left,
            # otherwise x <= threshold goes left
            go_left = np.where(np.isnan(x), self.missing_left[node], x <= self.threshold[node])
            node = np.where(go_left, self.left[node], self.right[node])
        leaves = self.value[node].reshape(n, -1, self.per_iteration)
        # scikit-learn starts from zeros + baseline and adds tree after tree; accumulate adds in
        # that order (np.sum could pair them differently and change the last bits)
        start = np.broadcast_to(0.0 + self.baseline, (n, 1, self.per_iteration))
        return np.add.accumulate(np.concatenate([start, leaves], axis=1), axis=1)[:, -1, :]

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Regressor: the estimator's ``predict``; classifier: its predicted classes."""
        raw = self.raw_predict(X)
        if hasattr(self.estimator, "classes_"):
            encoded = (raw.ravel() > 0).astype(int) if raw.shape[1] == 1 else np.argmax(raw, axis=1)
            return self.estimator.classes_[encoded]
        return self.estimator._loss.link.inverse(raw.ravel())

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """Classifier: the estimator's ``predict_proba``."""
        if not hasattr(self.estimator, "classes_"):
            raise UnsupportedForestError("predict_proba() of a regressor")
        return self.estimator._loss.predict_proba(self.raw_predict(X))
