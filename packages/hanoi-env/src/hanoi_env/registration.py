"""Gymnasium registration of the Hanoi environments (data, not code paths)."""

from __future__ import annotations

import gymnasium as gym

ENV_ID = "HanoiRobosuite-v0"


def register_envs() -> None:
    """Register ``HanoiRobosuite-v0``; safe to call more than once.

    Called on ``import hanoi_env`` and by Gymnasium's ``gymnasium.envs`` entry-point
    plugin loading, so ``gym.make("HanoiRobosuite-v0")`` works without importing first.
    """
    if ENV_ID in gym.registry:
        return
    gym.register(
        id=ENV_ID,
        entry_point="hanoi_env.env:HanoiRobosuiteEnv",
        kwargs={"n_blocks": 3},
        disable_env_checker=False,
    )
