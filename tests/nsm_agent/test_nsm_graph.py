"""Reading node-transition files into labelled transition graphs."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import nsm_hanoi_world as world
import pytest

from nsm_agent.symbolic.graph import GraphFormatError, parse_node_transitions, read_node_transitions


def _file(graph: dict) -> dict:
    return {"format": "hanoi-node-transitions", "version": 1, "source": {}, "graphs": [graph]}


def test_reads_generated_file(nsm_file: Path) -> None:
    data = read_node_transitions(nsm_file)
    kinds = [g.kind for g in data.graphs]
    assert kinds[0] == "demonstrations" and kinds.count("feasible") == len(kinds) - 1
    g = data.graph("feasible/blocks-1-2-3")
    assert g.size == (27, 78)
    assert g.objects == ["block1", "block2", "block3", "left", "middle", "right"]
    assert all(set(n.objects) == set(g.objects) for n in g.nodes)


def test_start_is_node_zero_and_numbering_is_breadth_first() -> None:
    raw = world.feasible_graph((1, 2))
    raw["nodes"] = list(reversed(raw["nodes"]))  # start is now last in the file
    g = parse_node_transitions(_file(raw)).graphs[0]
    assert g.nodes[0].id == raw["start"]
    assert [n.index for n in g.nodes] == list(range(len(g.nodes)))
    # breadth-first: every node after 0 has a predecessor with a smaller index
    for n in g.nodes[1:]:
        assert any(e.target == n.index and e.source < n.index for e in g.edges)
    dist = {0: 0}
    for n in g.nodes[1:]:
        dist[n.index] = 1 + min(dist[e.source] for e in g.edges if e.target == n.index and e.source in dist)
    assert [dist[i] for i in sorted(dist)] == sorted(dist.values())


def test_parallel_edges_with_different_labels_are_kept_duplicates_merged() -> None:
    raw = world.feasible_graph((1, 2))
    e0 = raw["edges"][0]
    raw["edges"].append({**e0, "label": "slide"})
    raw["edges"].append({**e0, "episode": 7})
    raw["edges"].append({**e0, "episode": 3})
    g = parse_node_transitions(_file(raw)).graphs[0]
    src, dst = g.node_by_id(e0["source"]).index, g.node_by_id(e0["target"]).index
    between = [e for e in g.edges if (e.source, e.target) == (src, dst)]
    assert sorted(e.label for e in between) == ["move", "slide"]
    assert next(e for e in between if e.label == "move").episodes == (3, 7)
    assert g.labels == ["move", "slide"]
    assert len(g.edges) == len(raw["edges"]) - 2


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.update(format="something-else"), "format is 'something-else'"),
        (lambda d: d.update(version=2), "version 2 is not supported; this reader knows version 1"),
        (lambda d: d.update(graphs=[]), "'graphs' must be a non-empty list"),
        (lambda d: d["graphs"][0].pop("nodes"), "missing key 'nodes'"),
        (lambda d: d["graphs"][0]["edges"][0].update(target="nowhere"), "unknown node id 'nowhere'"),
        (lambda d: d["graphs"][0]["nodes"][0]["objects"]["block1"].update(position=[0, 1]),
         "must be a list of 3 numbers"),
        (lambda d: d["graphs"][0]["nodes"][0]["objects"]["block1"].update(kind="peg"),
         "kind must be 'block' or 'area'"),
        (lambda d: d["graphs"][0]["nodes"][0]["objects"].update(
            ghost=copy.deepcopy(d["graphs"][0]["nodes"][0]["objects"]["left"])),
         "not in the graph's 'objects'"),
        (lambda d: d["graphs"][0].update(start="nowhere"), "start node 'nowhere'"),
        (lambda d: d["graphs"][0]["nodes"][0].update(state="abc"), "'state' must be list"),
    ],
)
def test_malformed_files_are_refused_with_clear_messages(mutate, message: str) -> None:
    data = _file(world.feasible_graph((1, 2)))
    mutate(data)
    with pytest.raises(GraphFormatError, match=message.replace("(", r"\(").replace("[", r"\[")):
        parse_node_transitions(data)


def test_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(GraphFormatError, match="no such file"):
        read_node_transitions(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(GraphFormatError, match="not a JSON file"):
        read_node_transitions(bad)
    bad.write_text(json.dumps([1, 2]))
    with pytest.raises(GraphFormatError, match="top level must be an object"):
        read_node_transitions(bad)
