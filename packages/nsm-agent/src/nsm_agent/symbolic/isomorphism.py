"""Does a domain's state space, explored from one state, equal a complete graph?

An independent check of verification (no ASP): breadth-first search over the ground
actions of the domain on the graph's objects, from the valuation of the graph's start
node, and comparison with the graph through the valuation. Used for the held-out
graphs of the report (``learning.json``), where the answer is recorded, not enforced.
"""

from __future__ import annotations

import itertools
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from nsm_agent.symbolic.domain import Domain, Fact
from nsm_agent.symbolic.graph import TransitionGraph
from nsm_agent.symbolic.learner.facts import action_name


@dataclass(frozen=True)
class StateSpace:
    """The reachable part of a domain's state space (``complete`` unless capped)."""

    states: dict[frozenset[Fact], int]
    edges: set[tuple[int, str, int]]
    complete: bool


def explore(
    domain: Domain, objects: Sequence[str], start: frozenset[Fact], statics: frozenset[Fact], max_states: int
) -> StateSpace:
    """Breadth-first search from ``start`` (fluents) with ``statics``, at most ``max_states``."""
    states = {start: 0}
    edges: set[tuple[int, str, int]] = set()
    queue = deque([start])
    complete = True
    groundings = [(a, b) for a in domain.actions for b in itertools.product(objects, repeat=a.arity)]
    while queue:
        s = queue.popleft()
        full = s | statics
        for action, binding in groundings:
            if action.applicable(full, binding):
                t = action.apply(full, binding) - statics
                if t not in states:
                    if len(states) >= max_states:
                        complete = False
                        continue
                    states[t] = len(states)
                    queue.append(t)
                edges.add((states[s], action.name, states[t]))
    return StateSpace(states, edges, complete)


def matches(graph: TransitionGraph, space: StateSpace, fluents: Mapping[int, frozenset[Fact]]) -> bool:
    """Whether ``space`` is ``graph`` under the node valuation ``fluents`` (node -> facts)."""
    if not space.complete or len(space.states) != len(graph.nodes):
        return False
    index = {}
    for n in graph.nodes:
        k = space.states.get(fluents[n.index])
        if k is None:
            return False
        index[n.index] = k
    if len(set(index.values())) != len(graph.nodes):
        return False
    want = {(index[e.source], action_name(e.label), index[e.target]) for e in graph.edges}
    return want == space.edges
