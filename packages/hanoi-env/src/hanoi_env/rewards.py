"""The env's reward modes: the detector's sparse sub-task reward, and a staged dense one.

``reward_mode="sparse"`` (the default, the paper's): +1 for each newly completed sub-task
(pick, place) of the evaluation detector, 0 otherwise.

``reward_mode="dense"``: the sparse reward plus a staged shaping term for the move the
optimal plan makes next from the tracked state (its block, and the area or block it goes
onto), in the manner of robosuite's ``reward_shaping`` for Lift and Stack. Four stages, each
worth at most 0.25, so the shaping is in [0, 1] and a completed sub-task (+1) is always worth
more than any shaping:

- reach: ``0.25 * (1 - tanh(10 * d))``, ``d`` the distance (m) from the grip site to the
  block's centre; full when the block is held.
- grasp: ``0.25`` while both finger pads hold the block.
- lift: ``0.25 * clip((z - z0) / (h - z0), 0, 1)`` while held, ``z`` the block's bottom,
  ``z0`` its bottom at rest on its source, ``h`` the clearance height: ``CLEARANCE``
  (0.03 m) above the higher of that rest height and the target's top; full when lifted to ``h``.
- carry: ``0.25 * lift_fraction * (1 - tanh(10 * d_xy))`` while held, ``d_xy`` the
  horizontal distance from the block to the target's centre; full over the target.

Holding another block than the one to move earns reach only. ``reward_mode="normalized_dense"``
is the dense reward divided by its largest value in one step (2: full shaping and one
sub-task) and clipped to [0, 1], for algorithms that want rewards of one scale.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from hanoi_env.task import BLOCKS, Configuration, Move

__all__ = ["CLEARANCE", "REWARD_MODES", "STAGE", "reward", "shaping"]

REWARD_MODES = ("sparse", "dense", "normalized_dense")
STAGE = 0.25  # each stage's largest term
CLEARANCE = 0.03  # m above the source's rest height and the target's top: the lift stage's goal
DENSE_MAX = 1.0 + 1.0  # full shaping and one completed sub-task in one step


def shaping(move: Move | None, config: Configuration, grip_pos: np.ndarray, block_pos: Mapping[int, np.ndarray],
            held: frozenset[int] | set[int], area_top: Mapping[str, np.ndarray]) -> float:
    """The staged term for ``move`` (None: the game is solved, 0). ``config`` is the tracked
    configuration (the block's source stack), ``area_top`` each area's top-surface centre."""
    if move is None:
        return 0.0
    b = move.block
    pos = np.asarray(block_pos[b], dtype=np.float64)
    if b not in held:
        return STAGE * (1.0 - float(np.tanh(10.0 * np.linalg.norm(np.asarray(grip_pos) - pos))))
    half = BLOCKS[b].half_size
    below = config.stack(move.source)
    below = below[: below.index(b)] if b in below else below
    rest = float(area_top[move.source][2]) + sum(2 * BLOCKS[x].half_size for x in below)
    if move.onto is None:
        target_xy, target_top = np.asarray(area_top[move.target][:2]), float(area_top[move.target][2])
    else:
        onto = np.asarray(block_pos[move.onto], dtype=np.float64)
        target_xy, target_top = onto[:2], float(onto[2]) + BLOCKS[move.onto].half_size
    height = max(rest, target_top) + CLEARANCE
    lifted = float(np.clip((pos[2] - half - rest) / (height - rest), 0.0, 1.0))
    carried = 1.0 - float(np.tanh(10.0 * np.linalg.norm(pos[:2] - target_xy)))
    return STAGE * (1.0 + 1.0 + lifted + lifted * carried)


def reward(mode: str, gained: int, shaped: float) -> float:
    """The step's reward in ``mode`` from the sub-tasks ``gained`` and the :func:`shaping` term."""
    if mode == "sparse":
        return float(gained)
    dense = float(gained) + shaped
    return dense if mode == "dense" else float(np.clip(dense / DENSE_MAX, 0.0, 1.0))
