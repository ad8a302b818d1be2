"""The learned STRIPS domain and the ground facts and valuations over it.

A :class:`Domain` is what the ASP learner chooses: predicates (arity 0..2, fluent or
static) and one :class:`ActionSchema` per edge label, whose atoms refer to the action's
parameters by 1-based index. Ground facts are plain tuples ``(predicate, *objects)``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

Fact = tuple[str, ...]
"""A ground atom: ``(predicate, object, ...)``, e.g. ``("p1", "left", "block3")``."""


def fact_str(fact: Fact) -> str:
    """PDDL spelling of a ground atom: ``(p1 left block3)``."""
    return "(" + " ".join(fact) + ")"


@dataclass(frozen=True)
class Predicate:
    name: str
    arity: int
    static: bool

    def __post_init__(self) -> None:
        if not 0 <= self.arity <= 2:
            raise ValueError(f"predicate {self.name}: arity must be 0..2, got {self.arity}")


@dataclass(frozen=True)
class Atom:
    """A predicate applied to action parameters (1-based indices)."""

    predicate: str
    args: tuple[int, ...]

    def ground(self, binding: Sequence[str]) -> Fact:
        return (self.predicate, *(binding[i - 1] for i in self.args))


@dataclass(frozen=True)
class Roles:
    """What an action's parameters are in the world, learned from the graph's poses.

    ``moved``: the parameter bound to the object that moves; ``onto``: the one bound to
    what it rests on afterwards; ``source``: what it rested on before (1-based indices,
    ``None`` where no parameter plays that role on every edge).
    """

    moved: int | None = None
    onto: int | None = None
    source: int | None = None


@dataclass(frozen=True)
class ActionSchema:
    name: str
    arity: int
    pre: tuple[Atom, ...]
    add: tuple[Atom, ...]
    delete: tuple[Atom, ...]
    distinct: tuple[tuple[int, int], ...] = ()
    roles: Roles = field(default_factory=Roles)

    def applicable(self, state: frozenset[Fact], binding: Sequence[str]) -> bool:
        if len(binding) != self.arity:
            return False
        if any(binding[i - 1] == binding[j - 1] for i, j in self.distinct):
            return False
        return all(a.ground(binding) in state for a in self.pre)

    def apply(self, state: frozenset[Fact], binding: Sequence[str]) -> frozenset[Fact]:
        """Successor: (state minus deletes) plus adds."""
        deleted = {a.ground(binding) for a in self.delete}
        return frozenset((state - deleted) | {a.ground(binding) for a in self.add})

    @property
    def size(self) -> int:
        return len(self.pre) + len(self.add) + len(self.delete) + len(self.distinct)


@dataclass(frozen=True)
class Domain:
    name: str
    predicates: tuple[Predicate, ...]
    actions: tuple[ActionSchema, ...]

    def predicate(self, name: str) -> Predicate:
        for p in self.predicates:
            if p.name == name:
                return p
        raise KeyError(name)

    def action(self, name: str) -> ActionSchema:
        for a in self.actions:
            if a.name == name.lower():
                return a
        raise KeyError(f"the domain has no action {name!r}; it has {[a.name for a in self.actions]}")

    @property
    def fluents(self) -> tuple[Predicate, ...]:
        return tuple(p for p in self.predicates if not p.static)

    @property
    def statics(self) -> tuple[Predicate, ...]:
        return tuple(p for p in self.predicates if p.static)

    @property
    def uses_distinct(self) -> bool:
        return any(a.distinct for a in self.actions)

    def summary(self) -> str:
        kinds = ", ".join(f"{p.name}/{p.arity}{' static' if p.static else ''}" for p in self.predicates)
        acts = ", ".join(f"{a.name}/{a.arity}" for a in self.actions)
        return f"predicates {kinds}; actions {acts}"

    # -- serialisation -------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "predicates": [{"name": p.name, "arity": p.arity, "static": p.static} for p in self.predicates],
            "actions": [
                {
                    "name": a.name,
                    "arity": a.arity,
                    "pre": [[x.predicate, *x.args] for x in a.pre],
                    "add": [[x.predicate, *x.args] for x in a.add],
                    "delete": [[x.predicate, *x.args] for x in a.delete],
                    "distinct": [list(d) for d in a.distinct],
                    "roles": {"moved": a.roles.moved, "onto": a.roles.onto, "source": a.roles.source},
                }
                for a in self.actions
            ],
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Domain:
        def atoms(rows: Iterable[Sequence[Any]]) -> tuple[Atom, ...]:
            return tuple(Atom(str(r[0]), tuple(int(i) for i in r[1:])) for r in rows)

        return cls(
            name=str(data["name"]),
            predicates=tuple(
                Predicate(str(p["name"]), int(p["arity"]), bool(p["static"])) for p in data["predicates"]
            ),
            actions=tuple(
                ActionSchema(
                    name=str(a["name"]),
                    arity=int(a["arity"]),
                    pre=atoms(a["pre"]),
                    add=atoms(a["add"]),
                    delete=atoms(a["delete"]),
                    distinct=tuple((int(i), int(j)) for i, j in a.get("distinct", [])),
                    roles=Roles(**a.get("roles", {})),
                )
                for a in data["actions"]
            ),
        )


@dataclass
class Valuation:
    """Truth of the domain's atoms over one graph's real objects.

    ``fluents[i]``: fluent facts true in node ``i``; ``statics``: true static facts;
    ``actions[k]``: the ground action ``(name, args)`` of edge ``k`` of the graph;
    ``node_ids[i]``: the file id of node ``i``.
    """

    graph: str
    objects: list[str]
    fluents: list[frozenset[Fact]]
    statics: frozenset[Fact]
    actions: list[tuple[str, tuple[str, ...]]]
    node_ids: list[str] = field(default_factory=list)

    def state(self, node: int) -> frozenset[Fact]:
        """Everything true in ``node``: its fluents and the statics."""
        return self.fluents[node] | self.statics
