"""Minimal bisimulation of a labelled transition graph by partition refinement.

Two nodes are bisimilar when they look the same and, for every label, each successor of
one is matched by a bisimilar successor of the other. Refinement starts from a partition
by an observation of the nodes (by default their recorded abstract state, so duplicate
nodes from different demonstrations merge and distinct states never do) and splits
blocks by their nodes' (label, successor block) signatures until nothing changes.

Demonstration graphs list only the transitions that were demonstrated, so two records
of the same state may show different edges; :func:`merge_observed` first merges nodes
with equal observations (uniting their edges), which is what the learner does before
refinement.

Starting from a single block instead (``observe=None``, refinement by action labels
alone) is the textbook bisimulation of an unobserved graph; on a Hanoi state space,
where every node has outgoing ``move`` edges and nothing else tells nodes apart, it
collapses the whole graph into one block, which is why the learner needs the
observations (or, equivalently, distinct valuations per node).
"""

from __future__ import annotations

from collections.abc import Callable, Hashable

from nsm_agent.symbolic.graph import Edge, Node, TransitionGraph

Observation = Callable[[Node], Hashable]


def observed_state(node: Node) -> Hashable:
    """The default observation: the node's recorded symbolic state vector."""
    return node.state


def bisimulation_blocks(
    graph: TransitionGraph, observe: Observation | None = observed_state
) -> list[list[int]]:
    """The coarsest bisimulation that refines the partition by ``observe``.

    Returns blocks of node indices, each sorted, ordered by their smallest index.
    ``observe=None`` starts from one block (labels alone).
    """
    key = {n.index: (observe(n) if observe is not None else None) for n in graph.nodes}
    initial: dict[Hashable, int] = {}
    block = {i: initial.setdefault(k, len(initial)) for i, k in key.items()}
    while True:
        signatures: dict[tuple, int] = {}
        refined = {}
        for n in graph.nodes:
            sig = (
                block[n.index],
                frozenset((e.label, block[e.target]) for e in graph.out_edges(n.index)),
            )
            refined[n.index] = signatures.setdefault(sig, len(signatures))
        if len(signatures) == len(set(block.values())):
            break
        block = refined
    groups: dict[int, list[int]] = {}
    for i in sorted(block):
        groups.setdefault(block[i], []).append(i)
    return sorted(groups.values(), key=lambda b: b[0])


def quotient(graph: TransitionGraph, blocks: list[list[int]]) -> TransitionGraph:
    """The graph whose nodes are ``blocks`` (the block of node 0 becomes node 0).

    Each block is represented by its first node (id, state and poses); edges between
    blocks are merged per label, episodes and the first commands kept.
    """
    blocks = sorted(blocks, key=lambda b: (0 not in b, b[0]))
    of = {i: k for k, b in enumerate(blocks) for i in b}
    by_index = {n.index: n for n in graph.nodes}
    nodes = [
        Node(k, by_index[b[0]].id, by_index[b[0]].state, by_index[b[0]].objects)
        for k, b in enumerate(blocks)
    ]
    merged: dict[tuple[int, str, int], Edge] = {}
    for e in graph.edges:
        key = (of[e.source], e.label, of[e.target])
        old = merged.get(key)
        episodes = tuple(sorted(set(e.episodes) | set(old.episodes if old else ())))
        merged[key] = Edge(key[0], e.label, key[2], episodes, old.commands if old else e.commands)
    return TransitionGraph(graph.name, graph.kind, list(graph.objects), nodes, list(merged.values()))


def minimal_bisimulation(
    graph: TransitionGraph, observe: Observation | None = observed_state
) -> TransitionGraph:
    """The quotient of ``graph`` by its coarsest bisimulation refining ``observe``."""
    return quotient(graph, bisimulation_blocks(graph, observe))


def merge_observed(graph: TransitionGraph, observe: Observation = observed_state) -> TransitionGraph:
    """Merge nodes with equal observations, uniting their edges (for partial graphs)."""
    groups: dict[Hashable, list[int]] = {}
    for n in graph.nodes:
        groups.setdefault(observe(n), []).append(n.index)
    return quotient(graph, list(groups.values()))
