"""ASP facts for a graph, its ground-action bindings and candidates, and a fixed domain.

Objects are numbered 1..K in the graph's ``objects`` order, labels 0.. in sorted order,
predicates 1..n with the fluents first (the numbering ``schema.lp`` uses).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Mapping, Sequence

from nsm_agent.symbolic.domain import Domain
from nsm_agent.symbolic.graph import TransitionGraph
from nsm_agent.symbolic.learner.anchors import EdgeAnchor, RoleHypothesis, candidate_bindings


def graph_facts(graph: TransitionGraph, n_objects: int | None = None, absent: bool = True) -> str:
    """``node/1``, ``edge/4``, ``label/1``, ``obj/1`` and ``absent/2`` facts.

    ``absent(N,X)``: the graph's object X has no pose in node N (it is not in that
    node's scene); only with ``absent`` and the graph's own objects (abstract objects,
    ``n_objects``, are not the graph's).
    """
    labels = {label: i for i, label in enumerate(graph.labels)}
    k = len(graph.objects) if n_objects is None else n_objects
    out = [f"node({n.index})." for n in graph.nodes]
    if absent and k == len(graph.objects):
        out += [
            f"absent({n.index},{x})."
            for n in graph.nodes
            for x, o in enumerate(graph.objects, start=1)
            if o not in n.objects
        ]
    out += [f"edge({i},{e.source},{labels[e.label]},{e.target})." for i, e in enumerate(graph.edges)]
    out += [f"label({i})." for i in labels.values()]
    out += [f"obj({x})." for x in range(1, k + 1)]
    return "\n".join(out)


class Bindings:
    """Every tuple of objects 1..K of the given arities, numbered consecutively."""

    def __init__(self, n_objects: int, arities: Iterable[int]):
        self.n_objects = n_objects
        self.arities = sorted(set(arities))
        self.offset: dict[int, int] = {}
        total = 0
        for a in self.arities:
            self.offset[a] = total
            total += n_objects**a

    def id(self, combo: Sequence[int]) -> int:
        """The number of the binding of objects ``combo`` (1-based object numbers)."""
        b = self.offset[len(combo)]
        for i, x in enumerate(combo):
            b += (x - 1) * self.n_objects ** (len(combo) - 1 - i)
        return b

    def facts(self) -> str:
        """``barity(B,A)`` and ``bval(B,I,X)`` (with ``bval(B,0,0)``) for every binding."""
        out = []
        for a in self.arities:
            for combo in itertools.product(range(1, self.n_objects + 1), repeat=a):
                b = self.id(combo)
                out.append(f"barity({b},{a}). bval({b},0,0).")
                out.extend(f"bval({b},{i},{x})." for i, x in enumerate(combo, start=1))
        return "\n".join(out)


def candidate_facts(
    graph: TransitionGraph,
    anchors: Sequence[EdgeAnchor] | None,
    bindings: Bindings,
    roles: RoleHypothesis | Mapping[str, RoleHypothesis] | None,
) -> str:
    """``cand(E,B)`` for the anchored edges, ``free(E)`` for the others.

    ``roles`` is given per edge label (or one for all labels); ``None``, or no anchors,
    leaves every edge free, as the abstract-object learner needs.
    """
    index = {o: i for i, o in enumerate(graph.objects, start=1)}
    out = []
    for e, edge in enumerate(graph.edges):
        hyp = roles.get(edge.label) if isinstance(roles, Mapping) else roles
        found: list[tuple[str, ...]] | None = [] if anchors is not None and hyp is not None else None
        for arity in bindings.arities if found is not None else ():
            more = candidate_bindings(anchors[e], arity, graph.objects, hyp)
            if more is None:
                found = None
                break
            found.extend(more)
        if found is None:
            out.append(f"free({e}).")
        else:
            out.extend(f"cand({e},{bindings.id([index[o] for o in t])})." for t in found)
    return "\n".join(out)


def predicate_ids(domain: Domain) -> dict[str, int]:
    """ASP ids of the domain's predicates: fluents first, then statics."""
    ordered = list(domain.fluents) + list(domain.statics)
    return {p.name: i for i, p in enumerate(ordered, start=1)}


def domain_facts(domain: Domain, graph: TransitionGraph) -> str:
    """The fixed domain as the facts ``schema.lp`` would choose."""
    ids = predicate_ids(domain)
    labels = {label: i for i, label in enumerate(graph.labels)}
    out = []
    for p in domain.predicates:
        kind = "static" if p.static else "fluent"
        out.append(f"{kind}({ids[p.name]}). arity({ids[p.name]},{p.arity}).")
    for label, lid in labels.items():
        action = domain.action(action_name(label))
        out.append(f"larity({lid},{action.arity}).")
        for kind, atoms in (("pre", action.pre), ("add", action.add), ("del", action.delete)):
            for atom in atoms:
                i, j = (*atom.args, 0, 0)[:2]
                out.append(f"{kind}({lid},{ids[atom.predicate]},{i},{j}).")
        out.extend(f"neq({lid},{i},{j})." for i, j in action.distinct)
    return "\n".join(out)


def action_name(label: str) -> str:
    """A PDDL-safe action name for an edge label."""
    name = "".join(c if c.isalnum() or c in "-_" else "-" for c in label.strip().lower())
    if not name or not name[0].isalpha():
        name = "a-" + name
    return name
