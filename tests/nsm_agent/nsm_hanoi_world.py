"""Towers-of-Hanoi node-transition graphs for the nsm-agent tests (and benches).

This module stands in for ``hanoi-env``'s collector, which nsm-agent must not import: it
encodes the rules of the game (only here, never in the package) and writes graphs in the
documented node-transition format (``docs/formats/node_transitions.md``), with nominal
object poses:

- areas ``left``, ``middle``, ``right`` at table-frame (x, y) = (0, -0.18), (0, 0.02),
  (0, 0.22) plus :data:`TABLE_OFFSET`, top surface at the table top z = 0.8;
- block ``i`` (1..10) a cube of half-size :func:`block_half_size` (0.02, 0.0225, ... m);
- a block's centre z = area top + sum of the full heights below it + its half-size.

Demonstration nodes get the recorded-pose noise of the dataset (Gaussian x, y noise with
std 1 cm shared by the blocks of one stack); feasible graphs use nominal poses.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

AREAS = ("left", "middle", "right")
AREA_XY = {"left": (0.0, -0.18), "middle": (0.0, 0.02), "right": (0.0, 0.22)}
TABLE_OFFSET = (0.1, 0.0)
TABLE_TOP_Z = 0.8
AREA_HALF_SIZE = (0.045, 0.045, 0.001)
COLOURS = {1: "blue", 2: "red", 3: "green", 4: "yellow", 5: "purple"}

# A configuration: one bottom-to-top tuple of block ids per area, in AREAS order.
Config = tuple[tuple[int, ...], ...]


def block_half_size(block: int) -> float:
    """Half-size of block ``block`` (1 is the smallest)."""
    return 0.02 + 0.0025 * (block - 1)


def block_name(block: int) -> str:
    return f"block{block}"


def colour(block: int) -> str:
    return COLOURS.get(block, f"colour{block}")


def all_configs(blocks: Sequence[int], n_areas: int = 3) -> list[Config]:
    """Every legal configuration: each area's stack in decreasing size, bottom to top."""
    out: list[Config] = []
    for assignment in itertools.product(range(n_areas), repeat=len(blocks)):
        stacks = [[] for _ in range(n_areas)]
        for b in sorted(blocks, reverse=True):
            stacks[assignment[sorted(blocks).index(b)]].append(b)
        out.append(tuple(tuple(s) for s in stacks))
    return sorted(set(out))


def legal_moves(config: Config) -> list[tuple[int, int, int, Config]]:
    """(block, from_area, to_area, successor) for every legal single move."""
    moves = []
    for a, stack in enumerate(config):
        if not stack:
            continue
        block = stack[-1]
        for b, target in enumerate(config):
            if a == b or (target and target[-1] < block):
                continue
            stacks = [list(s) for s in config]
            stacks[a].pop()
            stacks[b].append(block)
            moves.append((block, a, b, tuple(tuple(s) for s in stacks)))
    return moves


def tower(blocks: Sequence[int], area: int = 0, n_areas: int = 3) -> Config:
    stacks: list[tuple[int, ...]] = [() for _ in range(n_areas)]
    stacks[area] = tuple(sorted(blocks, reverse=True))
    return tuple(stacks)


def state_vector(config: Config, global_blocks: Sequence[int]) -> list[int]:
    """``area_index * 8 + height`` per block of ``global_blocks``, -1 if absent."""
    where = {b: (a, h) for a, stack in enumerate(config) for h, b in enumerate(stack)}
    return [where[b][0] * 8 + where[b][1] if b in where else -1 for b in global_blocks]


def node_id(config: Config, global_blocks: Sequence[int]) -> str:
    return "s" + "_".join("x" if v < 0 else str(v) for v in state_vector(config, global_blocks))


def object_poses(
    config: Config, rng: np.random.Generator | None = None, noise_std: float = 0.01
) -> dict[str, dict]:
    """Object entries of a node: areas then blocks, nominal or with per-stack xy noise."""
    objects: dict[str, dict] = {}
    for name in AREAS[: len(config)]:
        x, y = AREA_XY[name]
        objects[name] = {
            "kind": "area",
            "position": [TABLE_OFFSET[0] + x, TABLE_OFFSET[1] + y, TABLE_TOP_Z],
            "half_size": list(AREA_HALF_SIZE),
        }
    blocks = {}
    for a, stack in enumerate(config):
        x, y, _ = objects[AREAS[a]]["position"]
        if rng is not None and stack:
            x, y = x + rng.normal(0.0, noise_std), y + rng.normal(0.0, noise_std)
        z = TABLE_TOP_Z
        for b in stack:
            h = block_half_size(b)
            blocks[block_name(b)] = {
                "kind": "block",
                "position": [round(x, 6), round(y, 6), round(z + h, 6)],
                "half_size": [h, h, h],
            }
            z += 2 * h
    return {**dict(sorted(blocks.items())), **objects}


def commands(block: int, target: Config, to_area: int) -> list[str]:
    stack = target[to_area]
    where = (
        f"on the {colour(stack[-2])} block" if len(stack) > 1 else f"in the {AREAS[to_area]} area"
    )
    return [f"Pick the {colour(block)} block.", f"Place the {colour(block)} block {where}."]


def feasible_graph(
    blocks: Sequence[int], global_blocks: Sequence[int] | None = None, n_areas: int = 3
) -> dict:
    """The complete state space of one block set, as a ``feasible`` graph."""
    blocks = sorted(blocks)
    global_blocks = sorted(global_blocks or blocks)
    configs = all_configs(blocks, n_areas)
    nodes, edges = [], []
    for c in configs:
        nodes.append(
            {
                "id": node_id(c, global_blocks),
                "state": state_vector(c, global_blocks),
                "objects": object_poses(c),
            }
        )
        for block, _a, b, succ in legal_moves(c):
            edges.append(
                {
                    "source": node_id(c, global_blocks),
                    "label": "move",
                    "target": node_id(succ, global_blocks),
                    "commands": commands(block, succ, b),
                }
            )
    return {
        "name": "feasible/blocks-" + "-".join(map(str, blocks)),
        "kind": "feasible",
        "objects": [block_name(b) for b in blocks] + list(AREAS[:n_areas]),
        "start": node_id(tower(blocks, 0, n_areas), global_blocks),
        "nodes": nodes,
        "edges": edges,
    }


def demonstration_graph(
    rng: np.random.Generator,
    n_demos: int = 50,
    blocks: Sequence[int] = (1, 2, 3, 4),
    set_size: int = 3,
) -> tuple[dict, list[tuple[int, ...]]]:
    """Random legal single moves among random ``set_size``-of-``blocks`` configurations.

    Returns the graph and the block sets the demonstrations used.
    """
    sets = list(itertools.combinations(sorted(blocks), set_size))
    nodes: dict[str, dict] = {}
    edges = []
    used: set[tuple[int, ...]] = set()
    first = None
    for episode in range(n_demos):
        bset = sets[int(rng.integers(len(sets)))]
        used.add(bset)
        configs = all_configs(bset)
        config = configs[int(rng.integers(len(configs)))]
        moves = legal_moves(config)
        block, _a, b, succ = moves[int(rng.integers(len(moves)))]
        for c in (config, succ):
            nid = node_id(c, blocks)
            nodes.setdefault(
                nid,
                {"id": nid, "state": state_vector(c, blocks), "objects": object_poses(c, rng)},
            )
        first = first or node_id(config, blocks)
        edges.append(
            {
                "source": node_id(config, blocks),
                "label": "move",
                "target": node_id(succ, blocks),
                "episode": episode,
                "commands": commands(block, succ, b),
            }
        )
    graph = {
        "name": "demonstrations",
        "kind": "demonstrations",
        "objects": [block_name(b) for b in sorted(blocks)] + list(AREAS),
        "start": first,
        "nodes": list(nodes.values()),
        "edges": edges,
    }
    return graph, sorted(used)


def node_transition_file(
    seed: int = 0, n_demos: int = 50, blocks: Sequence[int] = (1, 2, 3, 4)
) -> dict:
    """A whole ``nsm-50``-like file: demonstrations, feasible graphs, 2-block sub-scenes."""
    rng = np.random.default_rng(seed)
    demo, used = demonstration_graph(rng, n_demos, blocks)
    graphs = [demo]
    subs: set[tuple[int, ...]] = set()
    for bset in used:
        graphs.append(feasible_graph(bset, blocks))
        subs.update(itertools.combinations(bset, 2))
    graphs.extend(feasible_graph(s, blocks) for s in sorted(subs))
    return {
        "format": "hanoi-node-transitions",
        "version": 1,
        "source": {"generator": "tests/nsm_agent/nsm_hanoi_world.py", "preset": "nsm-50", "seed": seed},
        "graphs": graphs,
    }


def single_graph_file(blocks: Iterable[int]) -> dict:
    """A file holding only the feasible graph of one block set (e.g. 4 or 5 blocks)."""
    blocks = sorted(blocks)
    return {
        "format": "hanoi-node-transitions",
        "version": 1,
        "source": {"generator": "tests/nsm_agent/nsm_hanoi_world.py"},
        "graphs": [feasible_graph(blocks, blocks)],
    }


def write(data: dict, path: Path) -> Path:
    path.write_text(json.dumps(data, indent=1))
    return path


def tower_objects(n_blocks: int, area: int = 0) -> dict[str, dict]:
    """Nominal poses of the standard ``n_blocks`` tower on area ``area`` (0 = left)."""
    return object_poses(tower(range(1, n_blocks + 1), area))


def hanoi_graph(n_blocks: int):
    """The feasible graph of blocks 1..n on three areas, generated from the rules (a TransitionGraph)."""
    from nsm_agent.symbolic.graph import parse_node_transitions

    return parse_node_transitions(single_graph_file(range(1, n_blocks + 1))).graphs[0]
