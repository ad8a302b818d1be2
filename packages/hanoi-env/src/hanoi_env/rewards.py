"""The env's reward modes: the detector's sparse sub-task reward, and a shaped dense one.

``reward_mode="sparse"`` (the default, the paper's): +1 for each newly completed sub-task
(pick, place) of the evaluation detector, 0 otherwise.

``reward_mode="dense"``: the sparse reward plus potential-based shaping (Ng, Harada and
Russell, 1999): ``shaping_gamma * phi(s') - phi(s)`` on every step, with the potential

    phi(s) = moves_done(s) + stages(s)

``moves_done`` the moves the tracked configuration has already made towards the goal
(the optimal plan length from the start minus the one from here), and ``stages`` a staged
term in [0, 1] for the move the optimal plan makes next (its block, and the area or block it
goes onto), in the manner of robosuite's ``reward_shaping`` for Lift and Stack; four stages,
each worth at most 0.25:

- reach: ``0.25 * (1 - tanh(10 * d))``, ``d`` the distance (m) from the grip site to the
  block's centre; full when the block is held.
- grasp: ``0.25`` while both finger pads hold the block.
- lift: ``0.25 * clip((z - z0) / (h - z0), 0, 1)`` while held, ``z`` the block's bottom,
  ``z0`` its bottom at rest on its source, ``h`` the clearance height: ``CLEARANCE``
  (0.03 m) above the higher of that rest height and the target's top; full when lifted to ``h``.
- carry: ``0.25 * lift_fraction * (1 - tanh(10 * d_xy))`` while held, ``d_xy`` the
  horizontal distance from the block to the target's centre; full over the target.

Within ``ON_XY_MAX`` (0.03 m, the detector's "on" radius) of the target's centre the lift
stage counts as full whatever the height, tapering to the measured lift at twice that radius,
so lowering the block onto its target loses nothing; a block let go there keeps the stages
it had when held (``0.25 * near * (3 + carried)``, ``near`` that taper), so releasing it
loses nothing while it settles. Holding another block than the one to move earns reach
only. ``phi`` runs from 0 at the start to the plan's length at the goal, and rises across a
placement (the placed move's full stages become one more move done, plus the next move's reach).

Why a difference of potentials and not the stages paid on every step: success ends the
episode, so a reward paid per step for being near the goal makes hovering over the target
worth more than placing (under a discount of 0.99, about 100 times the one-off place bonus).
A potential difference pays only for progress: over an episode it sums (discounted) to
``gamma**T * phi(s_T) - phi(s_0)``, so it cannot be farmed, and it leaves the sparse
reward's optimal policies optimal. Set ``shaping_gamma`` to the learner's discount (0.99,
Stable-Baselines3's default, unless told).

``reward_mode="normalized_dense"`` is the dense reward divided by its largest ordinary value
in one step (2: a full stage jump and one completed sub-task) and clipped to [-1, 1], for
algorithms that want rewards of one scale.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from hanoi_env.detector import ON_XY_MAX
from hanoi_env.task import BLOCKS, Configuration, Move

__all__ = ["CLEARANCE", "REWARD_MODES", "STAGE", "reward", "shaping"]

REWARD_MODES = ("sparse", "dense", "normalized_dense")
STAGE = 0.25  # each stage's largest term
CLEARANCE = 0.03  # m above the source's rest height and the target's top: the lift stage's goal
DENSE_MAX = 1.0 + 1.0  # a full stage jump and one completed sub-task in one step


def shaping(move: Move | None, config: Configuration, grip_pos: np.ndarray, block_pos: Mapping[int, np.ndarray],
            held: frozenset[int] | set[int], area_top: Mapping[str, np.ndarray]) -> float:
    """The staged term for ``move`` (None: the game is solved, 0). ``config`` is the tracked
    configuration (the block's source stack), ``area_top`` each area's top-surface centre."""
    if move is None:
        return 0.0
    b = move.block
    pos = np.asarray(block_pos[b], dtype=np.float64)
    if move.onto is None:
        target_xy, target_top = np.asarray(area_top[move.target][:2]), float(area_top[move.target][2])
    else:
        onto = np.asarray(block_pos[move.onto], dtype=np.float64)
        target_xy, target_top = onto[:2], float(onto[2]) + BLOCKS[move.onto].half_size
    d_xy = float(np.linalg.norm(pos[:2] - target_xy))
    carried = 1.0 - float(np.tanh(10.0 * d_xy))
    near = float(np.clip((2 * ON_XY_MAX - d_xy) / ON_XY_MAX, 0.0, 1.0))
    if b not in held:
        reach = STAGE * (1.0 - float(np.tanh(10.0 * np.linalg.norm(np.asarray(grip_pos) - pos))))
        return max(reach, STAGE * near * (3.0 + carried))  # let go over the target: as held there
    half = BLOCKS[b].half_size
    below = config.stack(move.source)
    below = below[: below.index(b)] if b in below else below
    rest = float(area_top[move.source][2]) + sum(2 * BLOCKS[x].half_size for x in below)
    height = max(rest, target_top) + CLEARANCE
    lifted = max(float(np.clip((pos[2] - half - rest) / (height - rest), 0.0, 1.0)), near)
    return STAGE * (1.0 + 1.0 + lifted + lifted * carried)


def reward(mode: str, gained: int, phi_before: float, phi_after: float, gamma: float) -> float:
    """The step's reward in ``mode`` from the sub-tasks ``gained`` and the potential ``phi``
    (moves done plus the next move's :func:`shaping` stages) before and after the step
    (``gamma``: the shaping's discount)."""
    if mode == "sparse":
        return float(gained)
    dense = float(gained) + gamma * phi_after - phi_before
    return dense if mode == "dense" else float(np.clip(dense / DENSE_MAX, -1.0, 1.0))
