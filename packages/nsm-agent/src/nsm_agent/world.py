"""Object poses the NSM reasons about: perceived or labelled blocks plus the fixed areas.

The grounding models read boxes (``kind``, ``position``, ``half_size``; an area's position
is the centre of its top surface). Blocks come from perception at run time and from the
collection's labels in training; the three areas are fixtures of the scene whose poses
the collection records in its node-transition file and the trained model keeps.
A goal given as a configuration (``{"left": [4, 3], "middle": [], "right": [2]}``,
bottom to top, the environment's reset info) becomes poses by stacking the blocks'
boxes on their areas.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Poses", "area_poses_from_node_file", "block_name", "configuration_poses", "object_poses", "top_of"]

Poses = dict[str, dict[str, Any]]


def block_name(block_id: int) -> str:
    """The object name of a block in grounding and plans (``block3``), as the collection names it."""
    return f"block{int(block_id)}"


def area_poses_from_node_file(path: str | Path) -> Poses:
    """The areas' boxes recorded in a node-transition file (its first node)."""
    doc = json.loads(Path(path).read_text())
    try:
        objects = doc["graphs"][0]["nodes"][0]["objects"]
    except (KeyError, IndexError, TypeError) as err:
        raise ValueError(f"{path}: no node with objects to read the areas from") from err
    areas = {k: dict(v) for k, v in objects.items() if v.get("kind") == "area"}
    if not areas:
        raise ValueError(f"{path}: its nodes hold no area objects")
    return areas


def object_poses(blocks: Mapping[int, Sequence[float]], half_sizes: Mapping[int, float], areas: Poses) -> Poses:
    """Grounding input from block centres by id, their half sizes, and the area boxes."""
    out = {name: dict(v) for name, v in areas.items()}
    for b, pos in blocks.items():
        h = float(half_sizes[b])
        out[block_name(b)] = {"kind": "block", "position": [float(x) for x in pos], "half_size": [h, h, h]}
    return out


def configuration_poses(stacks: Mapping[str, Sequence[int]], half_sizes: Mapping[int, float], areas: Poses) -> Poses:
    """Poses of a configuration: each area's blocks stacked from its surface, centred on it."""
    unknown = sorted(set(stacks) - set(areas))
    if unknown:
        raise ValueError(f"configuration names unknown area(s) {unknown}; the model knows {sorted(areas)}")
    blocks: dict[int, list[float]] = {}
    for area, ids in stacks.items():
        x, y, z = areas[area]["position"]
        for b in ids:
            h = float(half_sizes[int(b)])
            blocks[int(b)] = [x, y, z + h]
            z += 2 * h
    return object_poses(blocks, half_sizes, areas)


def top_of(name: str, poses: Poses) -> np.ndarray:
    """Top centre of an object: a block's top face, an area's surface."""
    p = poses[name]
    pos = np.array(p["position"], dtype=np.float64)
    if p["kind"] == "block":
        pos[2] += float(p["half_size"][2])
    return pos
