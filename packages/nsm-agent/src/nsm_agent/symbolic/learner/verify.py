"""Verification: find a valuation of a graph's real objects with the domain fixed.

The same ``transitions.lp`` as the learner, with the domain given as facts, the graph's
own objects, each edge offered only the bindings that bind its observed participants in
the roles the domain's actions have learned (:mod:`.anchors`), and, among the valuations
that reproduce the graph, the one with the fewest true atoms (``canonical.lp``), so that
atoms no transition constrains are false. Where several valuations have that fewest
number (open-world graphs have many), one clingo thread with its fixed seed makes the
choice reproducible (threads would race), and with it the grounding trained on it.
Core-guided optimisation (``--opt-strategy=usc``) proves the fewest atoms on one thread
in well under a second where branch-and-bound needed more than 120 s (25 demonstrations,
open world); on the 5-block graph one thread is as fast as two.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Sequence
from dataclasses import replace

import clingo

from nsm_agent.symbolic.domain import Domain, Fact, Roles, Valuation
from nsm_agent.symbolic.graph import TransitionGraph
from nsm_agent.symbolic.learner import facts
from nsm_agent.symbolic.learner.anchors import EdgeAnchor, RoleHypothesis, edge_anchors
from nsm_agent.symbolic.learner.solver import solve


class VerificationError(RuntimeError):
    """The domain does not reproduce a graph."""

    def __init__(self, graph: str, reason: str):
        self.graph = graph
        self.reason = reason
        super().__init__(f"the domain does not reproduce {graph}: {reason}")


def find_valuation(
    domain: Domain,
    graph: TransitionGraph,
    *,
    partial: bool = False,
    anchors: Sequence[EdgeAnchor] | None = None,
    time_limit: float = 120.0,
    threads: int | None = None,
) -> Valuation:
    """A valuation under which ``domain`` reproduces ``graph`` exactly (``threads``: 1 by default).

    Exactly: the ground actions applicable in each node map one-to-one onto its
    outgoing edges with the right label and successor, and distinct nodes get distinct
    valuations. With ``partial`` (demonstration graphs, which list only some edges)
    every edge must be reproduced but nodes may allow more actions than listed.
    Raises :class:`VerificationError`.
    """
    names = {a.name for a in domain.actions}
    missing = [label for label in graph.labels if facts.action_name(label) not in names]
    if missing:
        raise VerificationError(graph.name, f"no action for the edge labels {missing}")
    anchors = list(anchors) if anchors is not None else edge_anchors(graph)
    bindings = facts.Bindings(len(graph.objects), {a.arity for a in domain.actions})
    base = [
        facts.graph_facts(graph),
        bindings.facts(),
        facts.domain_facts(domain, graph),
        "partial." if partial else "",
    ]
    encodings = ["transitions.lp", "canonical.lp"]
    failure: VerificationError | None = None
    for roles in _role_hypotheses(domain, graph):
        text = "\n".join([*base, facts.candidate_facts(graph, anchors, bindings, roles)])
        try:
            valuation = _solve(domain, graph, encodings, text, time_limit, threads)
            if _twins(valuation) and not partial:
                valuation = _solve(domain, graph, [*encodings, "distinct.lp"], text, time_limit, threads)
            return valuation
        except VerificationError as exc:
            failure = failure or exc
    if failure is None:
        raise VerificationError(graph.name, "an action has no parameter that could bind the object that moves")
    raise failure


def _role_hypotheses(domain: Domain, graph: TransitionGraph) -> Iterator[dict[str, RoleHypothesis]]:
    """The learned roles if every action has them, else each choice of moved parameter."""
    actions = {label: domain.action(facts.action_name(label)) for label in graph.labels}
    if all(a.roles.moved is not None for a in actions.values()):
        yield {
            label: RoleHypothesis(a.roles.moved, a.roles.onto, a.roles.source)  # type: ignore[arg-type]
            for label, a in actions.items()
        }
        return
    labels = list(actions)
    for choice in itertools.product(*(range(1, actions[label].arity + 1) for label in labels)):
        yield {label: RoleHypothesis(moved=m) for label, m in zip(labels, choice, strict=True)}


def _solve(
    domain: Domain,
    graph: TransitionGraph,
    encodings: list[str],
    text: str,
    time_limit: float,
    threads: int | None,
) -> Valuation:
    outcome = solve(
        encodings,
        text,
        time_limit=time_limit,
        optimise=True,
        optimise_time=time_limit,
        threads=threads or 1,
        options=("--opt-strategy=usc",),
    )
    if outcome.status == "unsat":
        what = "distinct nodes that get distinct valuations" if "distinct.lp" in encodings else ""
        raise VerificationError(
            graph.name,
            f"no valuation of its {len(graph.nodes)} nodes reproduces its {len(graph.edges)} edges {what}".rstrip(),
        )
    if not outcome.has_model:
        raise VerificationError(graph.name, f"no valuation found within {time_limit:.0f} s")
    return decode_valuation(outcome.symbols, domain, graph)


def _twins(valuation: Valuation) -> list[tuple[int, int]]:
    seen: dict[frozenset[Fact], int] = {}
    out = []
    for i, f in enumerate(valuation.fluents):
        if f in seen:
            out.append((seen[f], i))
        seen.setdefault(f, i)
    return out


def decode_valuation(
    symbols: list[clingo.Symbol], domain: Domain, graph: TransitionGraph, objects: Sequence[str] | None = None
) -> Valuation:
    """Facts from ``hold/4``, ``sval/3`` and ``asgp/3`` atoms (objects 1..K named by ``objects``)."""
    ids = facts.predicate_ids(domain)
    by_id = {i: domain.predicate(n) for n, i in ids.items()}
    objs = list(objects) if objects is not None else graph.objects

    def fact(p: int, x: int, y: int) -> Fact:
        pred = by_id[p]
        return (pred.name, *[objs[v - 1] for v in (x, y)[: pred.arity]])

    fluents: list[set[Fact]] = [set() for _ in graph.nodes]
    statics: set[Fact] = set()
    args: dict[int, dict[int, str]] = {}
    for s in symbols:
        nums = [a.number for a in s.arguments]
        if s.name == "hold":
            fluents[nums[0]].add(fact(*nums[1:]))
        elif s.name == "sval":
            statics.add(fact(*nums))
        elif s.name == "asgp" and nums[1] > 0:
            args.setdefault(nums[0], {})[nums[1]] = objs[nums[2] - 1]
    actions = []
    for k, e in enumerate(graph.edges):
        bound = args.get(k, {})
        actions.append((facts.action_name(e.label), tuple(bound[i] for i in sorted(bound))))
    return Valuation(
        graph.name, list(objs), [frozenset(f) for f in fluents], frozenset(statics), actions,
        [n.id for n in graph.nodes],
    )


def infer_roles(domain: Domain, graph: TransitionGraph, valuation: Valuation) -> Domain:
    """Give each action the parameter roles that hold on every edge of ``graph``.

    A role (moved object, what it rests on after, before) goes to the first parameter
    whose object is that participant on every anchored edge of the action's label.
    """
    anchors = edge_anchors(graph)
    actions = []
    for action in domain.actions:
        edges = [
            (args, anchors[k])
            for k, (name, args) in enumerate(valuation.actions)
            if name == action.name and anchors[k].moved is not None
        ]

        def role(field_name: str, edges: list = edges, arity: int = action.arity) -> int | None:
            for i in range(1, arity + 1):
                if edges and all(args[i - 1] == getattr(a, field_name) for args, a in edges):
                    return i
            return None

        actions.append(replace(action, roles=Roles(moved=role("moved"), onto=role("after"), source=role("before"))))
    return replace(domain, actions=tuple(actions))


def explains_transition(
    domain: Domain, objects: Sequence[str], before: frozenset[Fact], after: frozenset[Fact], statics: frozenset[Fact]
) -> tuple[str, tuple[str, ...]] | None:
    """A ground action leading from ``before`` to ``after`` (fluents), if any."""
    state = before | statics
    for action in domain.actions:
        for binding in itertools.product(objects, repeat=action.arity):
            if action.applicable(state, binding) and action.apply(state, binding) - statics == after:
                return action.name, tuple(binding)
    return None
