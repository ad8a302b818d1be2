"""Plain-language meanings of learned predicates, found on the training graph.

Each learned predicate's valuation over the training nodes is compared with short
Boolean combinations (up to two conjunctions of up to two literals) of a small
vocabulary of generic spatial relations between objects, computed from the poses: "x is
y", "x is a block/area", "x rests directly on y", "nothing rests on x", "x is smaller
than y". The shortest combination that agrees on every atom of every node is reported
("holds exactly when ..."); failing that, the best one with its agreement.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from nsm_agent.symbolic.domain import Fact, Predicate
from nsm_agent.symbolic.graph import ObjectPose
from nsm_agent.symbolic.learner.anchors import support_of

Poses = dict[str, ObjectPose]
Relation = Callable[[Poses, dict[str, str | None], Sequence[str]], bool]


def _vocabulary(arity: int) -> list[tuple[str, Relation]]:
    """(phrase, test) pairs over the atom's arguments (named x, y)."""
    names = "xy"[:arity]
    out: list[tuple[str, Relation]] = []
    if arity == 2:
        out.append(("x = y", lambda p, s, a: a[0] == a[1]))
    for i, v in enumerate(names):
        out.append((f"{v} is a block", lambda p, s, a, i=i: p[a[i]].kind == "block"))
        out.append((f"nothing rests on {v}", lambda p, s, a, i=i: a[i] not in s.values()))
    if arity == 1:
        out.append(("x rests on an area", lambda p, s, a: s[a[0]] is not None and p[s[a[0]]].kind == "area"))
    if arity == 2:
        out.append(("x rests directly on y", lambda p, s, a: s[a[0]] == a[1]))
        out.append(("y rests directly on x", lambda p, s, a: s[a[1]] == a[0]))
        out.append(("x is smaller than y", lambda p, s, a: p[a[0]].half_size[0] < p[a[1]].half_size[0] - 1e-9))
        out.append(("y is smaller than x", lambda p, s, a: p[a[1]].half_size[0] < p[a[0]].half_size[0] - 1e-9))
    return out


@dataclass(frozen=True)
class Meaning:
    predicate: str
    arity: int
    static: bool
    text: str
    agreement: float  # fraction of atoms over all training nodes it matches
    atoms: int

    @property
    def exact(self) -> bool:
        return self.agreement == 1.0

    def sentence(self) -> str:
        args = ", ".join("xy"[: self.arity])
        head = f"{self.predicate}({args})" if self.arity else self.predicate
        kind = "static" if self.static else "fluent"
        if self.exact:
            return f"{head} ({kind}) holds exactly when {self.text}"
        return f"{head} ({kind}) agrees on {100 * self.agreement:.1f}% of {self.atoms} atoms with: {self.text}"


def describe(predicate: Predicate, samples: Sequence[tuple[Poses, frozenset[Fact]]]) -> Meaning:
    """The simplest phrase that matches ``predicate`` on (poses, true facts) samples."""
    vocab = _vocabulary(predicate.arity)
    rows, labels = [], []
    for poses, truth in samples:
        support = {o: support_of(poses, o) for o in poses}
        for args in itertools.product(sorted(poses), repeat=predicate.arity):
            rows.append([test(poses, support, args) for _, test in vocab])
            labels.append((predicate.name, *args) in truth)
    y = np.array(labels, dtype=bool)
    if y.all() or not y.any():
        return Meaning(predicate.name, predicate.arity, predicate.static, "always" if y.all() else "never", 1.0, len(y))
    X = np.array(rows, dtype=bool).reshape(len(rows), len(vocab))
    literals = [(vocab[i][0], X[:, i]) for i in range(len(vocab))]
    literals += [(_negate(vocab[i][0]), ~X[:, i]) for i in range(len(vocab))]
    terms = [(name, col, 1) for name, col in literals]
    terms += [
        (f"{a} and {b}", ca & cb, 2) for (a, ca), (b, cb) in itertools.combinations(literals, 2)
    ]
    # best: highest agreement, then fewest literals, then the first phrase in vocabulary order
    best = min(((-(col == y).mean(), size, k, name) for k, (name, col, size) in enumerate(terms)))
    if best[0] > -1.0:
        pairs = itertools.combinations(enumerate(terms), 2)
        best = min(
            best,
            *(
                (-((ca | cb) == y).mean(), sa + sb, len(terms) * (1 + i) + j, f"{a}, or {b}")
                for (i, (a, ca, sa)), (j, (b, cb, sb)) in pairs
            ),
        )
    return Meaning(predicate.name, predicate.arity, predicate.static, best[3], float(-best[0]), len(y))


def _negate(phrase: str) -> str:
    if phrase.startswith("nothing rests on "):
        return "something rests on " + phrase.removeprefix("nothing rests on ")
    negations = (
        (" is a ", " is not a "), (" rests ", " does not rest "), (" = ", " != "), (" is smaller", " is not smaller")
    )
    for a, b in negations:
        if a in phrase:
            return phrase.replace(a, b, 1)
    return "not " + phrase
