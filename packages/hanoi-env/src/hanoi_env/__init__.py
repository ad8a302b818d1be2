"""hanoi-env: Towers-of-Hanoi manipulation on robosuite, with its evaluation detector.

``import hanoi_env`` registers ``HanoiRobosuite-v0`` with Gymnasium::

    import gymnasium as gym
    env = gym.make("HanoiRobosuite-v0", n_blocks=3)

or, without importing first, ``gym.make("hanoi_env:HanoiRobosuite-v0")``. The registered
``TimeLimit`` is the paper's 7050 steps, set for 4 blocks; give 5-7 blocks their scaled cap::

    env = gym.make("HanoiRobosuite-v0", n_blocks=6, max_episode_steps=hanoi_env.scaled_step_cap(6))
"""

from hanoi_env.headless import configure_headless_gl

configure_headless_gl()  # before anything imports mujoco

from hanoi_env.registration import ENV_ID, register_envs, scaled_step_cap  # noqa: E402

register_envs()

__version__ = "0.1.0"
__all__ = ["ENV_ID", "__version__", "register_envs", "scaled_step_cap"]
