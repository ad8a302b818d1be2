"""Gymnasium registration of the Hanoi environments (data, not code paths)."""

from __future__ import annotations

import gymnasium as gym

ENV_ID = "HanoiRobosuite-v0"
PAPER_MAX_EPISODE_STEPS = 7050  # control steps; hanoi_env.benchmark.protocols' "paper" cap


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
        # the paper protocol's episode cap (its runner's horizon): a TimeLimit truncates there;
        # gym.make(..., max_episode_steps=N) sets another, -1 none
        max_episode_steps=PAPER_MAX_EPISODE_STEPS,
    )
