"""Grounding learned predicates in the world: object poses and sizes to PDDL facts.

One small classifier per learned predicate, trained (scikit-learn decision trees) on the
valuations the verifier found for the graphs' nodes, so that perception's estimate of a
new state (poses and sizes of 3, 4 or 5 blocks and the areas) becomes a PDDL init and a
goal configuration a PDDL goal.

Features are relative geometry of boxes only, never absolute positions or names:

- per object: is it a block, its half-sizes;
- per ordered pair (x, y): x = y, the gaps between their footprints along x and y
  (negative where they overlap), the vertical gaps between y's bottom and x's top and
  between x's bottom and y's top (zero where one rests on the other), and differences of
  half-sizes.

Where these do not decide a predicate (an atom like ``p(x, x)`` that depends on other
objects), a second stage adds relational context computed from the first stage's
predictions: for each predicate and each argument ``a`` of the atom, how many other
objects ``z`` have ``q(a, z)`` and ``q(z, a)`` (and ``q(a)`` for unary ``q``).

Trained trees are stored as plain arrays (JSON), not pickles, and evaluated here.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from nsm_agent.symbolic.domain import Domain, Fact, Predicate
from nsm_agent.symbolic.graph import ObjectPose

Poses = Mapping[str, ObjectPose]

UNARY_FEATURES = ("block", "hx", "hy", "hz")
PAIR_FEATURES = ("same", "gap_x", "gap_y", "gap_above", "gap_below", "dhx", "dhy", "dhz")


class GroundingError(ValueError):
    """A state the grounding models cannot read, or models that do not fit."""


def as_poses(objects: Mapping[str, ObjectPose | Mapping[str, Any]]) -> dict[str, ObjectPose]:
    """Accept node-transition style dicts (``kind``, ``position``, ``half_size``) or poses."""
    out = {}
    for name, value in objects.items():
        if isinstance(value, ObjectPose):
            out[name] = value
            continue
        try:
            kind = str(value["kind"])
            position = tuple(float(v) for v in value["position"])
            half = tuple(float(v) for v in value["half_size"])
        except (KeyError, TypeError, ValueError) as exc:
            raise GroundingError(f"object {name!r}: needs kind, position (3) and half_size (3): {exc}") from exc
        if kind not in ("block", "area") or len(position) != 3 or len(half) != 3:
            raise GroundingError(f"object {name!r}: kind must be block/area, position and half_size 3 numbers")
        if not all(math.isfinite(v) for v in (*position, *half)) or min(half) <= 0:
            raise GroundingError(f"object {name!r}: position must be 3 finite numbers and half_size 3 positive ones, "
                                 f"got position {list(position)}, half_size {list(half)}")
        out[name] = ObjectPose(kind, position, half)  # type: ignore[arg-type]
    return out


def _box(p: ObjectPose) -> tuple[np.ndarray, np.ndarray]:
    centre = np.array(p.position, dtype=float)
    if p.kind == "area":  # an area's position is the centre of its top surface
        centre[2] -= p.half_size[2]
    return centre, np.array(p.half_size, dtype=float)


def unary_features(p: ObjectPose) -> list[float]:
    return [1.0 if p.kind == "block" else 0.0, *p.half_size]


def pair_features(x: ObjectPose, y: ObjectPose, same: bool) -> list[float]:
    (cx, hx), (cy, hy) = _box(x), _box(y)
    gap = np.abs(cy - cx) - (hx + hy)
    above = (cy[2] - hy[2]) - (cx[2] + hx[2])
    below = (cx[2] - hx[2]) - (cy[2] + hy[2])
    return [1.0 if same else 0.0, gap[0], gap[1], above, below, *(hy - hx)]


def atom_features(poses: Poses, args: Sequence[str]) -> list[float]:
    """Stage-one features of the atom over ``args`` (0, 1 or 2 objects)."""
    if len(args) == 0:
        return []
    if len(args) == 1:
        return unary_features(poses[args[0]])
    x, y = poses[args[0]], poses[args[1]]
    return pair_features(x, y, args[0] == args[1]) + unary_features(x) + unary_features(y)


def context_features(
    predicates: Sequence[Predicate], truth: set[Fact], objects: Sequence[str], args: Sequence[str]
) -> list[float]:
    """Stage-two context: counts of other objects related to each argument by each predicate."""
    out: list[float] = []
    others = [z for z in objects if z not in args]
    for q in predicates:
        if q.arity == 0:
            out.append(1.0 if (q.name,) in truth else 0.0)
        elif q.arity == 1:
            out.extend(1.0 if (q.name, a) in truth else 0.0 for a in args)
            out.append(float(sum((q.name, z) in truth for z in objects)))
        else:
            for a in args:
                out.append(float(sum((q.name, a, z) in truth for z in others)))
                out.append(float(sum((q.name, z, a) in truth for z in others)))
    return out


@dataclass
class Tree:
    """A fitted binary decision tree as arrays (sklearn's layout)."""

    feature: list[int]
    threshold: list[float]
    left: list[int]
    right: list[int]
    positive: list[bool]

    @classmethod
    def fit(cls, X: np.ndarray, y: np.ndarray) -> Tree:
        from sklearn.tree import DecisionTreeClassifier

        if y.all() or not y.any() or X.shape[1] == 0:
            return cls([-2], [0.0], [-1], [-1], [bool(y.mean() >= 0.5) if len(y) else False])
        clf = DecisionTreeClassifier(random_state=0).fit(X.astype(np.float32), y)
        t = clf.tree_
        positive_class = list(clf.classes_).index(True)
        return cls(
            feature=[int(f) for f in t.feature],
            threshold=[float(v) for v in t.threshold],
            left=[int(c) for c in t.children_left],
            right=[int(c) for c in t.children_right],
            positive=[bool(np.argmax(v[0]) == positive_class) for v in t.value],
        )

    def predict(self, X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, dtype=np.float32)
        left, right = np.array(self.left), np.array(self.right)
        feature = np.maximum(np.array(self.feature), 0)
        threshold = np.array(self.threshold, dtype=np.float32)
        node = np.zeros(len(X), dtype=int)
        rows = np.arange(len(X))
        while True:
            inner = left[node] != -1
            if not inner.any():
                return np.array(self.positive, dtype=bool)[node]
            go_left = X[rows, feature[node]] <= threshold[node]
            node = np.where(inner, np.where(go_left, left[node], right[node]), node)

    def to_json(self) -> dict[str, Any]:
        return {
            "feature": self.feature, "threshold": self.threshold, "left": self.left, "right": self.right,
            "positive": self.positive,
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Tree:
        return cls(
            list(data["feature"]), list(data["threshold"]), list(data["left"]), list(data["right"]),
            list(data["positive"]),
        )


@dataclass
class PredicateModel:
    """The classifier of one predicate: stage one, and stage two where needed."""

    predicate: Predicate
    first: Tree
    second: Tree | None
    training_accuracy: float
    samples: int


@dataclass
class Grounder:
    """Turns object poses into the facts of a learned domain."""

    domain: Domain
    models: dict[str, PredicateModel]

    # -- prediction ----------------------------------------------------------------
    def ground(self, objects: Mapping[str, ObjectPose | Mapping[str, Any]]) -> frozenset[Fact]:
        """The facts (fluents and statics) that hold in the state given by ``objects``."""
        poses = as_poses(objects)
        if not poses:
            raise GroundingError("no objects given")
        names = sorted(poses)
        first: set[Fact] = set()
        atoms = {p.name: list(itertools.product(names, repeat=p.arity)) for p in self.domain.predicates}
        for p in self.domain.predicates:
            X = np.array([atom_features(poses, a) for a in atoms[p.name]], dtype=float).reshape(len(atoms[p.name]), -1)
            predicted = self.models[p.name].first.predict(X)
            first |= {(p.name, *a) for a, v in zip(atoms[p.name], predicted, strict=True) if v}
        out: set[Fact] = set()
        for p in self.domain.predicates:
            model = self.models[p.name]
            if model.second is None:
                out |= {f for f in first if f[0] == p.name}
                continue
            X = np.array(
                [
                    atom_features(poses, a) + context_features(self.domain.predicates, first, names, a)
                    for a in atoms[p.name]
                ],
                dtype=float,
            )
            out |= {(p.name, *a) for a, v in zip(atoms[p.name], model.second.predict(X), strict=True) if v}
        return frozenset(out)

    # -- training ------------------------------------------------------------------
    @classmethod
    def train(cls, domain: Domain, samples: Sequence[tuple[Poses, frozenset[Fact]]]) -> Grounder:
        """Fit one model per predicate on (poses, true facts) samples."""
        if not samples:
            raise GroundingError("no training samples")
        models: dict[str, PredicateModel] = {}
        firsts: list[set[Fact]] = [set() for _ in samples]
        data: dict[str, tuple[list[list[float]], list[bool], list[tuple[int, tuple[str, ...]]]]] = {}
        for p in domain.predicates:
            rows, labels, where = [], [], []
            for k, (poses, truth) in enumerate(samples):
                for a in itertools.product(sorted(poses), repeat=p.arity):
                    rows.append(atom_features(poses, a))
                    labels.append((p.name, *a) in truth)
                    where.append((k, a))
            data[p.name] = (rows, labels, where)
            X = np.array(rows, dtype=float).reshape(len(rows), -1)
            y = np.array(labels, dtype=bool)
            tree = Tree.fit(X, y)
            predicted = tree.predict(X)
            for (k, a), v in zip(where, predicted, strict=True):
                if v:
                    firsts[k].add((p.name, *a))
            models[p.name] = PredicateModel(p, tree, None, float((predicted == y).mean()), len(y))
        for p in domain.predicates:
            if models[p.name].training_accuracy == 1.0:
                continue
            rows, labels, where = data[p.name]
            X = np.array(
                [
                    row + context_features(domain.predicates, firsts[k], sorted(samples[k][0]), a)
                    for row, (k, a) in zip(rows, where, strict=True)
                ],
                dtype=float,
            )
            y = np.array(labels, dtype=bool)
            tree = Tree.fit(X, y)
            models[p.name] = PredicateModel(p, models[p.name].first, tree, float((tree.predict(X) == y).mean()), len(y))
        return cls(domain, models)

    # -- serialisation -------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        return {
            "features": {"unary": list(UNARY_FEATURES), "pair": list(PAIR_FEATURES)},
            "models": {
                name: {
                    "first": m.first.to_json(),
                    "second": m.second.to_json() if m.second else None,
                    "training_accuracy": m.training_accuracy,
                    "samples": m.samples,
                }
                for name, m in self.models.items()
            },
        }

    @classmethod
    def from_json(cls, domain: Domain, data: Mapping[str, Any]) -> Grounder:
        models = {}
        for p in domain.predicates:
            m = data["models"][p.name]
            models[p.name] = PredicateModel(
                p,
                Tree.from_json(m["first"]),
                Tree.from_json(m["second"]) if m["second"] else None,
                float(m["training_accuracy"]),
                int(m["samples"]),
            )
        return cls(domain, models)
