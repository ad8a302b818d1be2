"""Node-transition files as labelled transition graphs.

Reads ``node_transitions.json`` (format ``hanoi-node-transitions``, version 1, documented
in ``docs/formats/node_transitions.md``) into :class:`TransitionGraph` objects. Nodes are
renumbered so that the start node is 0 and the others follow in breadth-first order
(nodes unreachable from the start come last, in file order). Parallel edges with
different labels are kept; an edge repeated with the same label (two demonstrations of
the same transition) is kept once, with all its episodes.
"""

from __future__ import annotations

import json
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

FORMAT = "hanoi-node-transitions"
VERSION = 1


class GraphFormatError(ValueError):
    """A node-transition file that does not follow the documented format."""


@dataclass(frozen=True)
class ObjectPose:
    """One object of a node: its kind, world position (m) and half-sizes (m).

    ``position`` is the centre of a block and the centre of the top surface of an area.
    """

    kind: str
    position: tuple[float, float, float]
    half_size: tuple[float, float, float]

    @property
    def top(self) -> float:
        """Height of the object's top surface."""
        return self.position[2] + (self.half_size[2] if self.kind == "block" else 0.0)

    @property
    def bottom(self) -> float:
        """Height of the object's bottom surface."""
        if self.kind == "block":
            return self.position[2] - self.half_size[2]
        return self.position[2] - 2 * self.half_size[2]

    def to_json(self) -> dict[str, Any]:
        return {"kind": self.kind, "position": list(self.position), "half_size": list(self.half_size)}


@dataclass(frozen=True)
class Node:
    """A graph node: its index (0 = start), file id, state vector and object poses."""

    index: int
    id: str
    state: tuple[int, ...]
    objects: Mapping[str, ObjectPose]


@dataclass(frozen=True)
class Edge:
    """A labelled transition between node indices."""

    source: int
    label: str
    target: int
    episodes: tuple[int, ...] = ()
    commands: tuple[str, ...] = ()


@dataclass
class TransitionGraph:
    """A labelled transition graph over the objects ``objects``; node 0 is the start."""

    name: str
    kind: str
    objects: list[str]
    nodes: list[Node]
    edges: list[Edge]
    _out: dict[int, list[Edge]] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._out = {n.index: [] for n in self.nodes}
        for e in self.edges:
            self._out[e.source].append(e)

    @property
    def labels(self) -> list[str]:
        return sorted({e.label for e in self.edges})

    def out_edges(self, node: int) -> list[Edge]:
        return self._out[node]

    def node_by_id(self, node_id: str) -> Node:
        for n in self.nodes:
            if n.id == node_id:
                return n
        raise KeyError(node_id)

    @property
    def size(self) -> tuple[int, int]:
        """(number of nodes, number of edges)."""
        return len(self.nodes), len(self.edges)

    def __str__(self) -> str:
        return f"{self.name} ({len(self.nodes)} nodes, {len(self.edges)} edges, {len(self.objects)} objects)"


@dataclass
class NodeTransitionFile:
    """A whole node-transition file: where it came from and its graphs."""

    source: dict[str, Any]
    graphs: list[TransitionGraph]

    def graph(self, name: str) -> TransitionGraph:
        for g in self.graphs:
            if g.name == name:
                return g
        raise KeyError(f"no graph named {name!r}; the file has {[g.name for g in self.graphs]}")

    def of_kind(self, kind: str) -> list[TransitionGraph]:
        return [g for g in self.graphs if g.kind == kind]


def read_node_transitions(path: str | Path) -> NodeTransitionFile:
    """Read and validate a node-transition file (raises :class:`GraphFormatError`)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise GraphFormatError(f"{path}: no such file") from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise GraphFormatError(f"{path}: not a JSON file ({exc})") from exc
    return parse_node_transitions(data, where=str(path))


def parse_node_transitions(data: Any, where: str = "<data>") -> NodeTransitionFile:
    """Validate the decoded JSON of a node-transition file and build its graphs."""
    if not isinstance(data, dict):
        raise GraphFormatError(f"{where}: top level must be an object, got {type(data).__name__}")
    fmt, version = data.get("format"), data.get("version")
    if fmt != FORMAT:
        raise GraphFormatError(f"{where}: format is {fmt!r}, this reader knows {FORMAT!r}")
    if not isinstance(version, int) or version > VERSION or version < 1:
        raise GraphFormatError(
            f"{where}: format {FORMAT!r} version {version!r} is not supported; this reader knows version {VERSION}"
        )
    graphs = data.get("graphs")
    if not isinstance(graphs, list) or not graphs:
        raise GraphFormatError(f"{where}: 'graphs' must be a non-empty list")
    out = [parse_graph(g, f"{where}: graphs[{i}]") for i, g in enumerate(graphs)]
    return NodeTransitionFile(source=dict(data.get("source") or {}), graphs=out)


def _require(obj: Mapping[str, Any], key: str, kind: type | tuple[type, ...], where: str) -> Any:
    if not isinstance(obj, Mapping):
        raise GraphFormatError(f"{where}: must be an object")
    if key not in obj:
        raise GraphFormatError(f"{where}: missing key {key!r}")
    value = obj[key]
    if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
        names = kind.__name__ if isinstance(kind, type) else "/".join(k.__name__ for k in kind)
        raise GraphFormatError(f"{where}: {key!r} must be {names}, got {type(value).__name__}")
    return value


def _vector(value: Any, where: str) -> tuple[float, float, float]:
    if (
        not isinstance(value, list)
        or len(value) != 3
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    ):
        raise GraphFormatError(f"{where}: must be a list of 3 numbers, got {value!r}")
    return (float(value[0]), float(value[1]), float(value[2]))


def _pose(value: Any, where: str) -> ObjectPose:
    kind = _require(value, "kind", str, where)
    if kind not in ("block", "area"):
        raise GraphFormatError(f"{where}: kind must be 'block' or 'area', got {kind!r}")
    half = _vector(_require(value, "half_size", list, where), f"{where}.half_size")
    if min(half) <= 0:
        raise GraphFormatError(f"{where}.half_size: sizes must be positive, got {half}")
    return ObjectPose(kind, _vector(_require(value, "position", list, where), f"{where}.position"), half)


def parse_graph(data: Any, where: str) -> TransitionGraph:
    """Build one :class:`TransitionGraph` from its JSON object."""
    name = _require(data, "name", str, where)
    where = f"{where} ({name})"
    kind = _require(data, "kind", str, where)
    objects = _require(data, "objects", list, where)
    if not all(isinstance(o, str) for o in objects) or len(set(objects)) != len(objects):
        raise GraphFormatError(f"{where}: 'objects' must be distinct strings")
    raw_nodes = _require(data, "nodes", list, where)
    raw_edges = _require(data, "edges", list, where)
    if not raw_nodes:
        raise GraphFormatError(f"{where}: 'nodes' is empty")
    by_id: dict[str, tuple[tuple[int, ...], dict[str, ObjectPose]]] = {}
    order: list[str] = []
    for i, n in enumerate(raw_nodes):
        w = f"{where}: nodes[{i}]"
        nid = _require(n, "id", str, w)
        state = _require(n, "state", list, w)
        if not all(isinstance(s, int) and not isinstance(s, bool) for s in state):
            raise GraphFormatError(f"{w}: 'state' must be a list of integers")
        raw_objects = _require(n, "objects", dict, w)
        poses = {o: _pose(p, f"{w}.objects[{o!r}]") for o, p in raw_objects.items()}
        unknown = set(poses) - set(objects)
        if unknown:
            raise GraphFormatError(f"{w}: objects {sorted(unknown)} are not in the graph's 'objects'")
        if nid in by_id:
            if by_id[nid][0] != tuple(state):
                raise GraphFormatError(f"{w}: node id {nid!r} repeated with a different state")
            continue
        by_id[nid] = (tuple(state), poses)
        order.append(nid)
    edges_raw: list[tuple[str, str, str, int | None, tuple[str, ...]]] = []
    for i, e in enumerate(raw_edges):
        w = f"{where}: edges[{i}]"
        src, label, dst = (_require(e, k, str, w) for k in ("source", "label", "target"))
        for end in (src, dst):
            if end not in by_id:
                raise GraphFormatError(f"{w}: unknown node id {end!r}")
        episode = e.get("episode")
        if episode is not None and (not isinstance(episode, int) or isinstance(episode, bool)):
            raise GraphFormatError(f"{w}: 'episode' must be an integer")
        cmds = e.get("commands", [])
        if not isinstance(cmds, list) or not all(isinstance(c, str) for c in cmds):
            raise GraphFormatError(f"{w}: 'commands' must be a list of strings")
        edges_raw.append((src, label, dst, episode, tuple(cmds)))
    start = data.get("start", order[0])
    if start not in by_id:
        raise GraphFormatError(f"{where}: start node {start!r} is not among the nodes")
    index = _bfs_order(start, order, [(s, d) for s, _, d, _, _ in edges_raw])
    nodes = sorted(
        (Node(index[nid], nid, by_id[nid][0], by_id[nid][1]) for nid in order), key=lambda n: n.index
    )
    return TransitionGraph(name, kind, list(objects), nodes, _merge_edges(edges_raw, index))


def _bfs_order(start: str, order: Sequence[str], pairs: Iterable[tuple[str, str]]) -> dict[str, int]:
    succ: dict[str, list[str]] = {nid: [] for nid in order}
    for s, d in pairs:
        succ[s].append(d)
    index = {start: 0}
    queue = deque([start])
    while queue:
        for d in succ[queue.popleft()]:
            if d not in index:
                index[d] = len(index)
                queue.append(d)
    for nid in order:
        index.setdefault(nid, len(index))
    return index


def _merge_edges(
    raw: Iterable[tuple[str, str, str, int | None, tuple[str, ...]]], index: Mapping[str, int]
) -> list[Edge]:
    merged: dict[tuple[int, str, int], tuple[list[int], tuple[str, ...]]] = {}
    for src, label, dst, episode, cmds in raw:
        key = (index[src], label, index[dst])
        episodes, _ = merged.setdefault(key, ([], cmds))
        if episode is not None:
            episodes.append(episode)
    return [
        Edge(s, label, d, tuple(sorted(eps)), cmds)
        for (s, label, d), (eps, cmds) in sorted(merged.items())
    ]
