"""Gymnasium registration of the Hanoi environments (data, not code paths)."""

from __future__ import annotations

import gymnasium as gym

ENV_ID = "HanoiRobosuite-v0"
PAPER_MAX_EPISODE_STEPS = 7050  # control steps; hanoi_env.benchmark.protocols' "paper" cap
# the game the paper's cap was set for: 4 blocks, 15 optimal moves (470 steps per move)
PAPER_CAP_REFERENCE_MOVES = 15


def scaled_step_cap(n_blocks: int, cap: int = PAPER_MAX_EPISODE_STEPS,
                    reference_moves: int = PAPER_CAP_REFERENCE_MOVES) -> int:
    """The episode cap of an ``n_blocks`` game: ``cap`` up to ``reference_moves`` optimal moves
    (the paper's 7050 steps up to its 4-block game), beyond that in proportion to the tower's
    ``2**n - 1`` moves: 14,570 steps for 5 blocks, 29,610 for 6, 59,690 for 7.

    ``gym.make("HanoiRobosuite-v0", n_blocks=6, max_episode_steps=scaled_step_cap(6))``
    gives a larger game the time the registered 7050-step ``TimeLimit`` gives 4 blocks."""
    moves = 2 ** int(n_blocks) - 1
    if moves <= reference_moves:
        return int(cap)
    return -(-int(cap) * moves // reference_moves)  # ceil


def register_envs() -> None:
    """Register ``HanoiRobosuite-v0``; safe to call more than once.

    Called on ``import hanoi_env``. Gymnasium 1.x no longer loads ``gymnasium.envs`` entry
    points (0.x did; the entry point stays for it), so a script that does not import
    ``hanoi_env`` names the module in the id: ``gym.make("hanoi_env:HanoiRobosuite-v0")``
    imports it first (Gymnasium's ``module:id`` form). A bare ``gym.make("HanoiRobosuite-v0")``
    without the import is Gymnasium's ``NameNotFound``.
    """
    if ENV_ID in gym.registry:
        return
    gym.register(
        id=ENV_ID,
        entry_point="hanoi_env.env:HanoiRobosuiteEnv",
        kwargs={"n_blocks": 3},
        disable_env_checker=False,
        # the paper protocol's episode cap (its runner's horizon, set for 4 blocks): a TimeLimit
        # truncates there; gym.make(..., max_episode_steps=N) sets another (scaled_step_cap(n)
        # for 5-7 blocks), -1 none
        max_episode_steps=PAPER_MAX_EPISODE_STEPS,
    )
