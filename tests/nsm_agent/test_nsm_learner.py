"""The ASP learner: simplest domain for a graph, verification with the domain fixed."""

from __future__ import annotations

import itertools
import time
from collections import deque

import pytest

from nsm_agent.symbolic.domain import Domain, Fact, Valuation
from nsm_agent.symbolic.graph import TransitionGraph
from nsm_agent.symbolic.learner.search import LearnerConfig, NoModelError, learn_schema
from nsm_agent.symbolic.learner.verify import VerificationError, find_valuation, infer_roles


def reachable(domain: Domain, objects: list[str], init: frozenset[Fact], statics: frozenset[Fact]):
    """Breadth-first state space of the domain from ``init`` (independent of the ASP)."""
    seen = {init: 0}
    edges = set()
    queue = deque([init])
    while queue:
        s = queue.popleft()
        for a in domain.actions:
            for b in itertools.product(objects, repeat=a.arity):
                if a.applicable(s | statics, b):
                    t = a.apply(s | statics, b) - statics
                    if t not in seen:
                        seen[t] = len(seen)
                        queue.append(t)
                    edges.add((seen[s], seen[t]))
    return seen, edges


def assert_reproduces(domain: Domain, graph: TransitionGraph, v: Valuation) -> None:
    """The valuation maps the graph one-to-one onto the domain's reachable state space."""
    states, edges = reachable(domain, v.objects, v.fluents[0], v.statics)
    assert len(states) == len(graph.nodes)
    assert len(set(v.fluents)) == len(graph.nodes)
    index = {v.fluents[n.index]: states[v.fluents[n.index]] for n in graph.nodes}
    assert {(index[v.fluents[e.source]], index[v.fluents[e.target]]) for e in graph.edges} == edges


@pytest.fixture(scope="module")
def learned3(graph3: TransitionGraph):
    model = learn_schema(graph3, LearnerConfig())
    domain = infer_roles(model.domain, graph3, find_valuation(model.domain, graph3))
    return model, domain


def test_learns_hanoi_on_three_blocks(learned3, graph3: TransitionGraph) -> None:
    model, domain = learned3
    assert_reproduces(model.domain, graph3, model.valuation)
    # one binary fluent, one binary static, one 3-parameter move
    assert [(p.arity, p.static) for p in domain.predicates] == [(2, False), (2, True)]
    [move] = domain.actions
    assert (move.name, move.arity) == ("move", 3)
    assert model.optimal
    assert {a.status for a in model.attempts[:-1]} == {"unsat"}  # everything simpler was refuted
    # the parameters' roles are learned from the poses
    assert move.roles.moved is not None and move.roles.onto is not None and move.roles.source is not None
    assert len({move.roles.moved, move.roles.onto, move.roles.source}) == 3
    assert_reproduces(domain, graph3, find_valuation(domain, graph3))


def test_verifies_on_larger_graphs(learned3, graph4: TransitionGraph, graph5: TransitionGraph) -> None:
    _, domain = learned3
    for g in (graph4, graph5):
        v = find_valuation(domain, g)
        assert_reproduces(domain, g, v)
        # the moved object of every edge is the one bound to the learned role
        moved = domain.actions[0].roles.moved
        for e, (_, args) in zip(g.edges, v.actions, strict=True):
            src, dst = g.nodes[e.source].objects, g.nodes[e.target].objects
            changed = [o for o in src if src[o].position != dst[o].position]
            assert changed == [args[moved - 1]]


def test_two_blocks_give_a_domain_that_does_not_generalise(graph3: TransitionGraph) -> None:
    """The 2-block graph has a simpler explanation than Hanoi's; the 3-block graph refutes it.

    With two blocks the smaller one is never covered, so "can receive a block" is a
    unary static; the learner finds that, and verification on three blocks fails, which is
    why learn_domain falls back to the next larger graph.
    """
    from nsm_hanoi_world import hanoi_graph

    g2 = hanoi_graph(2)
    model = learn_schema(g2, LearnerConfig())
    domain = infer_roles(model.domain, g2, find_valuation(model.domain, g2))
    assert_reproduces(domain, g2, find_valuation(domain, g2))
    assert any(p.static and p.arity == 1 for p in domain.predicates)
    with pytest.raises(VerificationError, match="no valuation of its 27 nodes reproduces its 78 edges"):
        find_valuation(domain, graph3)


def test_no_model_within_limits_lists_what_was_tried(graph3: TransitionGraph) -> None:
    with pytest.raises(NoModelError) as err:
        learn_schema(graph3, LearnerConfig(max_predicates=1))
    text = str(err.value)
    assert "no domain within the search limits explains" in text
    assert text.count("unsat") == 4  # fluents=1, statics=0, action arity 0..3
    assert "objects=6 fluents=1 statics=0 action_arity<=3: unsat" in text


def test_time_limits_are_enforced(graph3: TransitionGraph) -> None:
    start = time.monotonic()
    with pytest.raises(NoModelError) as err:
        learn_schema(graph3, LearnerConfig(objects="abstract", min_objects=6, attempt_time_limit=1.0),
                     deadline=time.monotonic() + 4)
    assert time.monotonic() - start < 10
    assert "timeout" in str(err.value)


def test_abstract_objects_are_invented() -> None:
    """Without observed objects the learner picks how many it needs (Bonet & Geffner)."""
    from nsm_hanoi_world import hanoi_graph

    g1 = hanoi_graph(1)  # one block on three areas: 3 nodes, 6 edges, 4 file objects
    model = learn_schema(g1, LearnerConfig(objects="abstract"))
    assert model.hyper.objects < len(g1.objects)
    assert model.valuation.objects == [f"o{i}" for i in range(1, model.hyper.objects + 1)]
    assert_reproduces(model.domain, g1, model.valuation)
