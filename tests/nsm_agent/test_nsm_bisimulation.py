"""Minimal bisimulation: observations keep states apart, labels alone do not."""

from __future__ import annotations

from pathlib import Path

import pytest

from nsm_agent.symbolic.bisimulation import (
    bisimulation_blocks,
    merge_observed,
    minimal_bisimulation,
)
from nsm_agent.symbolic.graph import Edge, Node, TransitionGraph, read_node_transitions


def _with_twins(graph: TransitionGraph) -> TransitionGraph:
    """Every state recorded twice (as by two demonstrations), edges spread over both copies."""
    n = len(graph.nodes)
    twins = [Node(n + k, f"{node.id}-again", node.state, node.objects) for k, node in enumerate(graph.nodes)]
    edges = []
    for k, e in enumerate(graph.edges):
        for source in (e.source, n + e.source):  # both records of the source show the move
            edges.append(Edge(source, e.label, e.target if k % 2 else n + e.target, (k,)))
    return TransitionGraph(graph.name, "demonstrations", graph.objects, list(graph.nodes) + twins, edges)


def _per_demonstration_copies(graph: TransitionGraph) -> TransitionGraph:
    """Each edge recorded as its own demonstration, with fresh copies of both nodes."""
    nodes = list(graph.nodes)
    edges = []
    for k, e in enumerate(graph.edges):
        src, dst = graph.nodes[e.source], graph.nodes[e.target]
        a = Node(len(nodes), f"demo{k}-start", src.state, src.objects)
        b = Node(len(nodes) + 1, f"demo{k}-end", dst.state, dst.objects)
        nodes += [a, b]
        edges.append(Edge(a.index, e.label, b.index, (k,)))
    return TransitionGraph(graph.name, "demonstrations", graph.objects, nodes, edges)


def test_duplicate_nodes_from_demonstrations_merge(graph3: TransitionGraph) -> None:
    doubled = _with_twins(graph3)
    assert doubled.size == (54, 156)
    q = minimal_bisimulation(doubled)
    assert q.size == (27, 78)
    assert q.nodes[0].state == graph3.nodes[0].state
    assert sorted(n.state for n in q.nodes) == sorted(n.state for n in graph3.nodes)


def test_partial_records_of_a_state_merge_by_observation(graph3: TransitionGraph) -> None:
    copies = _per_demonstration_copies(graph3)
    assert copies.size == (27 + 2 * 78, 78)
    # Strictly, a record showing one move is not bisimilar to the full state ...
    assert len(minimal_bisimulation(copies).nodes) > 27
    # ... so partial demonstrations are first merged by what was observed.
    merged = minimal_bisimulation(merge_observed(copies))
    assert merged.size == (27, 78)
    assert sorted(ep for e in merged.edges for ep in e.episodes) == list(range(78))


def test_distinct_observed_states_never_merge(graph3: TransitionGraph) -> None:
    blocks = bisimulation_blocks(graph3)
    assert len(blocks) == len(graph3.nodes)


def test_refinement_by_labels_alone_collapses_hanoi_to_one_block(graph3: TransitionGraph) -> None:
    """Why the learner needs the observations (or distinct valuations per node).

    Every Hanoi state has outgoing ``move`` edges and nothing else tells states apart,
    so "every node can move to a node that can move ..." makes all nodes bisimilar:
    the coarsest bisimulation without observations is a single block.
    """
    assert bisimulation_blocks(graph3, observe=None) == [list(range(27))]
    q = minimal_bisimulation(graph3, observe=None)
    assert q.size == (1, 1)  # one node with a move self-loop


def test_labels_split_nodes_that_observations_do_not() -> None:
    # a -x-> b, c -y-> b, all observed alike: a and c differ by their labels, b by having no edge
    obs = (0,)
    nodes = [Node(i, f"n{i}", obs, {}) for i in range(3)]
    g = TransitionGraph("t", "feasible", [], nodes, [Edge(0, "x", 1), Edge(2, "y", 1)])
    assert bisimulation_blocks(g) == [[0], [1], [2]]
    g2 = TransitionGraph("t", "feasible", [], nodes, [Edge(0, "x", 1), Edge(2, "x", 1)])
    assert bisimulation_blocks(g2) == [[0, 2], [1]]


def test_on_the_real_file_bisimulation_merges_nothing() -> None:
    """What the README says: starting from the recorded states, on nsm-50 the quotient is
    the graph itself (feasible graphs have one node per state; demonstration graphs are
    merged by state first)."""
    real = Path(__file__).resolve().parents[2] / "tests" / "fixtures" / "nsm-50" / "node_transitions.json"
    if not real.is_file():
        pytest.skip("tests/fixtures/nsm-50 is not checked out")
    for g in read_node_transitions(real).graphs:
        g = merge_observed(g) if g.kind == "demonstrations" else g
        assert len({n.state for n in g.nodes}) == len(g.nodes)
        blocks = bisimulation_blocks(g)
        assert all(len(b) == 1 for b in blocks), g.name
        q = minimal_bisimulation(g)
        assert (len(q.nodes), len(q.edges)) == (len(g.nodes), len(g.edges))
