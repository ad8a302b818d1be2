"""Demonstrations cut into the four action-step sub-policies of a learned operator.

Each demonstration of an NSM collection is one move, one ground operator of the learned
domain. Which objects it moves and onto what comes from the learned domain itself: the
first and last frames' labelled poses are grounded with the learned predicates, a
planner finds the one-step plan between them, and the step's learned roles name the
moved block and its support. Sub-step boundaries come from what the demonstration shows,
never from the demonstrator's internal phases: the sub-task index (pick, place) and the
gripper command ``action[6]`` cut it into

| sub-policy | sub-task | gripper command |
|---|---|---|
| ``reach_pick`` | pick | open (-1) |
| ``grasp`` | pick | close (+1) |
| ``reach_place`` | place | close (+1) |
| ``release`` | place | open (-1) |

Read with pyarrow (no video needed: skills see features computed from the labels).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nsm_agent.skills.features import skill_features_batch
from nsm_agent.world import Poses, area_poses_from_node_file, block_name, object_poses, top_of

__all__ = ["SUBSTEPS", "Demonstration", "DemonstrationSet", "load_demonstrations", "mirrored", "segment_boundaries",
           "segment_length_summary", "start_height_range"]

SUBSTEPS: tuple[str, ...] = ("reach_pick", "grasp", "reach_place", "release")
_EXPECTED = ((0, -1.0), (0, 1.0), (1, 1.0), (1, -1.0))  # (sub-task, gripper sign) per sub-step
_COLUMNS = ("episode_index", "frame_index", "observation.state", "action", "subtask_index",
            "label.block_pos", "label.block_present")


@dataclass
class Demonstration:
    """One demonstrated move: its ground operator, per-frame features and actions, sub-steps."""

    episode: int
    step: tuple[str, ...]  # the ground plan step, e.g. ("move", "block2", "block4", "left")
    moved: str
    onto: str
    features: np.ndarray  # (T, F)
    actions: np.ndarray  # (T, 7)
    segments: dict[str, tuple[int, int]]  # sub-step -> [start, end) frames
    start_height_m: float = float("nan")  # the grip site's height above the table at the first frame


@dataclass
class DemonstrationSet:
    demonstrations: list[Demonstration] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)  # "episode K: why"
    table_z: float = 0.0
    areas: Poses = field(default_factory=dict)


# The mirror y -> -y of the world (the areas lie symmetric about y = 0): M = diag(1, -1, 1).
# Positions' y and the hand rotation's entries R_ij with exactly one index y change sign
# (R' = M R M); an angular command is a pseudovector, w' = det(M) M w = (-wx, wy, -wz).
_MIRROR_FEATURES = ("moved_dy", "onto_dy", "r10", "r01", "r21")
_MIRROR_ACTION = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0])


def mirrored(demo: Demonstration) -> Demonstration:
    """The demonstration seen in a mirror across the plane y = 0 (data augmentation).

    Every feature is relative to the hand or a height, so the mirrored move is one the
    same arm can make in the same scene mirrored; it fills in starts the collection drew
    on one side only (a game's next pick begins over the area it last placed on, up to
    40 cm away, where 50 demonstrations give a handful of samples per side).
    """
    from nsm_agent.skills.features import FEATURE_NAMES

    features = demo.features.copy()
    for name in _MIRROR_FEATURES:
        features[:, FEATURE_NAMES.index(name)] *= -1.0
    return Demonstration(demo.episode, demo.step, demo.moved, demo.onto, features, demo.actions * _MIRROR_ACTION,
                         dict(demo.segments), demo.start_height_m)


def segment_length_summary(demos: DemonstrationSet, substep: str) -> dict[str, int]:
    """Frames the demonstrations spent in ``substep``: ``frames_median`` and ``frames_max``
    (the agent's per-sub-step timeouts are set from them; see ``NSMAgent``)."""
    lengths = [d.segments[substep][1] - d.segments[substep][0] for d in demos.demonstrations if substep in d.segments]
    if not lengths:
        return {}
    return {"frames_median": int(np.median(lengths)), "frames_max": int(max(lengths))}


def start_height_range(demos: DemonstrationSet) -> list[float] | None:
    """The lowest and highest grip-site height above the table the demonstrations start from
    (the agent's back-off must end within it: see ``nsm_agent.agent.provenance``)."""
    heights = [d.start_height_m for d in demos.demonstrations if np.isfinite(d.start_height_m)]
    return [round(min(heights), 4), round(max(heights), 4)] if heights else None


def segment_boundaries(subtask: np.ndarray, gripper: np.ndarray) -> list[tuple[tuple[int, float], int, int]]:
    """Runs of constant (sub-task, gripper sign): ``((subtask, sign), start, end)``."""
    key = list(zip(subtask.astype(int).tolist(), np.where(gripper > 0, 1.0, -1.0).tolist(), strict=True))
    runs, start = [], 0
    for t in range(1, len(key) + 1):
        if t == len(key) or key[t] != key[start]:
            runs.append((key[start], start, t))
            start = t
    return runs


def _read_frames(root: Path):
    import pandas as pd
    import pyarrow.parquet as pq

    files = sorted((root / "data").rglob("*.parquet"))
    if not files:
        raise FileNotFoundError(f"{root}: no data/*.parquet files (not a LeRobot v3.0 dataset)")
    names = set(pq.read_schema(files[0]).names)
    missing = [c for c in _COLUMNS if c not in names]
    if missing:
        raise ValueError(
            f"{root} has no {missing} columns: skills need an NSM collection with training labels "
            "(hanoi-env collect --preset nsm-50)"
        )
    return pd.concat([pq.read_table(f, columns=list(_COLUMNS)).to_pandas() for f in files])


def perceived_positions(pos: np.ndarray, episode: int, perceived: dict[str, np.ndarray], window: int) -> np.ndarray:
    """Block positions (T, 5, 3) as the agent sees them: perceived estimates where a camera saw
    the block (else the last seen one, else the label), through the agent's causal per-axis
    median over ``window`` frames."""
    out = pos.copy()
    sel = perceived["episode"] == episode
    frames, blocks, est = perceived["frame"][sel], perceived["block"][sel], perceived["position"][sel]
    for b in np.unique(blocks):
        seen = np.full((len(pos), 3), np.nan)
        mask = blocks == b
        seen[frames[mask]] = est[mask]
        history: list[np.ndarray] = []
        for t in range(len(pos)):
            if not np.isnan(seen[t, 0]):
                history = [*history, seen[t]][-window:]
            if history:
                out[t, b - 1] = np.median(np.array(history), axis=0)
    return out


def load_demonstrations(root: str | Path, learned, planner: str = "auto",
                        progress: Callable[[Iterable[int]], Iterable[int]] | None = None,
                        perceived: dict[str, np.ndarray] | None = None, median_window: int = 5) -> DemonstrationSet:
    """Cut every episode of the collection at ``root`` into sub-steps (see the module docstring).

    ``learned`` is the :class:`~nsm_agent.symbolic.learned_domain.LearnedDomain` learned from
    the collection's node-transition file. Operator roles always come from the labels;
    features come from ``perceived`` estimates when given (``episode``, ``frame``, ``block``,
    ``position`` arrays, e.g. cross-fitted perception) through the agent's median filter.
    """
    root = Path(root)
    manifest = json.loads((root / "hanoi_collection.json").read_text())
    half = {int(b["id"]): float(b["half_size"]) for b in manifest["blocks"]}
    areas = area_poses_from_node_file(root / "node_transitions.json")
    table_z = float(np.mean([a["position"][2] for a in areas.values()]))
    frames = _read_frames(root)
    out = DemonstrationSet(table_z=table_z, areas=areas)
    episodes = sorted(frames["episode_index"].unique().tolist())
    for ep in progress(episodes) if progress else episodes:
        rows = frames[frames["episode_index"] == ep].sort_values("frame_index")
        state = np.stack(rows["observation.state"].to_numpy()).astype(np.float64)
        action = np.stack(rows["action"].to_numpy()).astype(np.float64)
        subtask = np.array([int(np.ravel(s)[0]) for s in rows["subtask_index"]])
        pos = np.stack(rows["label.block_pos"].to_numpy()).reshape(len(rows), -1, 3).astype(np.float64)
        present = [b for b in range(1, pos.shape[1] + 1) if np.ravel(rows["label.block_present"].iloc[0])[b - 1]]
        runs = segment_boundaries(subtask, action[:, 6])
        if tuple(k for k, _, _ in runs) != _EXPECTED:
            out.skipped.append(f"episode {ep}: sub-steps {[k for k, _, _ in runs]}, expected {list(_EXPECTED)}")
            continue
        first = object_poses({b: pos[0, b - 1] for b in present}, half, areas)
        last = object_poses({b: pos[-1, b - 1] for b in present}, half, areas)
        try:
            plan = learned.plan(learned.problem_from_poses(first, last), planner=planner)
        except Exception as err:  # a demonstration the learned domain cannot explain is left out, with the reason
            out.skipped.append(f"episode {ep}: no one-step plan between its first and last frame ({err})")
            continue
        if len(plan.steps) != 1:
            out.skipped.append(f"episode {ep}: {len(plan.steps)} plan steps between its first and last frame")
            continue
        roles = learned.step_objects(plan.steps[0])
        if roles.moved is None or roles.onto is None:
            out.skipped.append(f"episode {ep}: the learned action {roles.action} has no moved/onto roles")
            continue
        moved_id = int(roles.moved.removeprefix("block"))
        if perceived is not None:
            pos = perceived_positions(pos, int(ep), perceived, median_window)
        others = [b for b in present if block_name(b) != roles.moved]
        if roles.onto in areas:
            onto_top = np.broadcast_to(top_of(roles.onto, last), (len(rows), 3))
        else:
            onto_id = int(roles.onto.removeprefix("block"))
            onto_top = pos[:, onto_id - 1] + np.array([0.0, 0.0, half[onto_id]])
        highest = np.max(np.stack([pos[:, b - 1, 2] + half[b] for b in others], axis=1), axis=1) if others else \
            np.full(len(rows), np.nan)
        features = skill_features_batch(state, pos[:, moved_id - 1], half[moved_id], onto_top, highest, table_z)
        out.demonstrations.append(Demonstration(
            episode=int(ep), step=(plan.steps[0].action, *plan.steps[0].args), moved=roles.moved, onto=roles.onto,
            features=features, actions=action,
            segments={name: (s, e) for name, (_, s, e) in zip(SUBSTEPS, runs, strict=True)},
            start_height_m=float(state[0, 2] - table_z),
        ))
    return out
