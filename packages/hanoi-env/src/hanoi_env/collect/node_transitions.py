"""The node-transition file (schema: docs/formats/node_transitions.md, version 1).

Built from what the demonstrations recorded (start and end configurations and object
poses of each stacking demonstration) plus, marked ``feasible``, every stacking move the
world allows among the abstract states of each block set used and of its 2-block
sub-scenes. The world lists moves with :meth:`Configuration.legal_moves`; the file itself
only records states, poses and labelled transitions, never a rule.
"""

from __future__ import annotations

import itertools
import json
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from hanoi_env.task import AREAS, BLOCKS, Configuration

FORMAT = "hanoi-node-transitions"
VERSION = 1
LABEL = "move"

__all__ = ["FORMAT", "LABEL", "VERSION", "NodeTransitionBuilder"]


def _area_objects() -> dict[str, dict]:
    from hanoi_env.scene import AREA_HALF_SIZE, area_centre

    return {
        a: {"kind": "area", "position": [round(float(v), 5) for v in area_centre(a)], "half_size": list(AREA_HALF_SIZE)}
        for a in AREAS
    }


def _block_object(b: int, pos: Sequence[float]) -> dict:
    h = BLOCKS[b].half_size
    return {"kind": "block", "position": [round(float(v), 5) for v in pos], "half_size": [h, h, h]}


class NodeTransitionBuilder:
    """Accumulates demonstrations, then writes the file."""

    def __init__(self, source: Mapping):
        self.source = dict(source)
        self.demo_nodes: dict[str, dict] = {}
        self.demo_edges: list[dict] = []
        self.block_sets: set[tuple[int, ...]] = set()
        self.start: str | None = None

    def add_demonstration(
        self,
        episode: int,
        before: Configuration,
        after: Configuration,
        poses_before: Mapping[int, Sequence[float]],
        poses_after: Mapping[int, Sequence[float]],
        commands: Sequence[str],
    ) -> None:
        """Record one demonstration: abstract start/end states and observed block poses."""
        for config, poses in ((before, poses_before), (after, poses_after)):
            key = config.key()
            if key not in self.demo_nodes:  # the first observation of a state is kept
                self.demo_nodes[key] = {"config": config, "poses": {b: list(poses[b]) for b in config.blocks}}
        if self.start is None:
            self.start = before.key()
        self.block_sets.add(before.blocks)
        self.demo_edges.append(
            {"source": before.key(), "label": LABEL, "target": after.key(), "episode": int(episode),
             "commands": list(commands)}
        )

    def _node(self, config: Configuration, poses: Mapping[int, Sequence[float]], block_ids: Sequence[int]) -> dict:
        objects = {BLOCKS[b].name: _block_object(b, poses[b]) for b in config.blocks}
        objects.update(_area_objects())
        return {"id": config.key(), "state": config.state_vector(block_ids), "objects": objects}

    def _feasible_graph(self, ids: tuple[int, ...], block_ids: Sequence[int]) -> dict:
        from hanoi_env.scene import nominal_block_positions

        configs = [Configuration.from_assignment(dict(zip(ids, areas, strict=True)))
                   for areas in itertools.product(AREAS, repeat=len(ids))]
        nodes = [self._node(c, nominal_block_positions(c), block_ids) for c in configs]
        edges = [
            {"source": c.key(), "label": LABEL, "target": c.apply(m).key()}
            for c in configs
            for m in c.legal_moves()
        ]
        tower = Configuration.tower(ids, "left").key()
        return {
            "name": "feasible/blocks-" + "-".join(map(str, ids)),
            "kind": "feasible",
            "objects": [BLOCKS[b].name for b in ids] + list(AREAS),
            "start": tower,
            "nodes": nodes,
            "edges": edges,
        }

    def to_dict(self) -> dict:
        if not self.demo_edges:
            raise ValueError("no demonstrations were recorded")
        all_ids = sorted({b for s in self.block_sets for b in s})
        demo = {
            "name": "demonstrations",
            "kind": "demonstrations",
            "objects": [BLOCKS[b].name for b in all_ids] + list(AREAS),
            "start": self.start,
            "nodes": [self._node(n["config"], n["poses"], all_ids) for n in self.demo_nodes.values()],
            "edges": self.demo_edges,
        }
        sets: set[tuple[int, ...]] = set()
        for s in self.block_sets:
            sets.add(s)
            sets.update(itertools.combinations(s, 2) if len(s) > 2 else ())
        graphs = [demo] + [self._feasible_graph(s, all_ids) for s in sorted(sets, key=lambda s: (-len(s), s))]
        return {"format": FORMAT, "version": VERSION, "source": self.source, "block_ids": all_ids, "graphs": graphs}

    def write(self, path: Path) -> Path:
        """Write atomically (a temp file renamed into place)."""
        path = Path(path)
        tmp = path.with_suffix(".tmp")
        with open(tmp, "w") as f:
            json.dump(self.to_dict(), f, indent=1, default=_json_default)
        os.replace(tmp, path)
        return path

    @classmethod
    def replay(cls, source: Mapping, records: Iterable[Mapping]) -> NodeTransitionBuilder:
        """Rebuild from stored per-episode records (used on ``--resume``)."""
        b = cls(source)
        for r in records:
            b.add_demonstration(
                r["episode"],
                Configuration.from_mapping(r["before"]),
                Configuration.from_mapping(r["after"]),
                {int(k): v for k, v in r["poses_before"].items()},
                {int(k): v for k, v in r["poses_after"].items()},
                r["commands"],
            )
        return b


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
