"""The env ``lerobot-eval`` steps: a hanoi-bench setting's episodes with LeRobot's observation keys.

:class:`LeRobotHanoiEnv` wraps ``HanoiRobosuite-v0`` made for the setting and protocol. Its
``reset(seed=s)`` plays the harness's episode of reset seed ``s``
(:func:`hanoi_env.benchmark.settings.episode_spec`: its blocks, start and goal, and the reset
seed itself), its observations are LeRobot's environment format (``pixels`` with ``image``
and ``wrist_image``, ``agent_pos``; ``lerobot.envs.utils.preprocess_observation`` maps them
onto the collection's features), and it truncates at ``episode_length`` steps. Written here
because LeRobot's own wrappers are per-suite (LIBERO, Meta-World); this is the same few lines
for this env.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from hanoi_env.spec import AGENTVIEW, WRIST, check_camera_size
from hanoi_env.task import END_TO_END_PROMPT

__all__ = ["LeRobotHanoiEnv", "check_arguments", "make_env"]

IMAGES = {"image": AGENTVIEW, "wrist_image": WRIST}  # LeRobot's pixels key -> the env's


def check_arguments(setting: object, start: object, protocol: object, camera_size: object,
                    episode_length: object) -> None:
    """``ValueError`` naming the valid choices for a bad ``--env.*`` value."""
    from hanoi_env.benchmark.protocols import PROTOCOLS
    from hanoi_env.benchmark.settings import SETTINGS, STARTS

    if setting not in SETTINGS:
        raise ValueError(f"--env.task={setting!r} is not a hanoi-bench setting; choose one of {sorted(SETTINGS)}")
    if start not in STARTS:
        raise ValueError(f"--env.start={start!r} is not valid; choose one of {list(STARTS)}")
    if protocol not in PROTOCOLS:
        raise ValueError(f"--env.protocol={protocol!r} is not valid; choose one of {sorted(PROTOCOLS)}")
    check_camera_size(camera_size, "--env.observation_size")
    if isinstance(episode_length, bool) or not isinstance(episode_length, int) or episode_length < 1:
        raise ValueError(f"--env.episode_length={episode_length!r} must be a positive integer")


def default_episode_length(setting: object, protocol: object) -> int:
    """The protocol's step cap of the setting (7050 up to 4 blocks, scaled beyond); 7050 when
    either name is unknown (:func:`check_arguments` then names the valid ones)."""
    from hanoi_env.benchmark.protocols import PROTOCOLS
    from hanoi_env.benchmark.settings import SETTINGS
    from hanoi_env.registration import PAPER_MAX_EPISODE_STEPS

    if setting not in SETTINGS or protocol not in PROTOCOLS:
        return PAPER_MAX_EPISODE_STEPS
    return PROTOCOLS[protocol].episode_cap(SETTINGS[setting].n_blocks) or PAPER_MAX_EPISODE_STEPS


def make_env(setting: str = "hanoi3", start: str = "tower", protocol: str = "paper", camera_size: int = 256,
             episode_length: int | None = None, render_mode: str = "rgb_array") -> LeRobotHanoiEnv:
    """``HanoiLeRobot-v0``'s entry point."""
    return LeRobotHanoiEnv(setting, start, protocol, camera_size, episode_length, render_mode)


class LeRobotHanoiEnv(gym.Env):
    """A hanoi-bench setting's episodes in LeRobot's environment format (module docstring)."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, setting: str = "hanoi3", start: str = "tower", protocol: str = "paper",
                 camera_size: int = 256, episode_length: int | None = None, render_mode: str = "rgb_array"):
        from hanoi_env.benchmark.protocols import get_protocol
        from hanoi_env.benchmark.settings import get_setting
        from hanoi_env.env import HanoiRobosuiteEnv

        p = get_protocol(protocol)
        if episode_length is None:
            episode_length = default_episode_length(setting, protocol)
        check_arguments(setting, start, protocol, camera_size, episode_length)
        self.setting, self.start, self.protocol = get_setting(setting), start, p
        self._max_episode_steps = int(episode_length)
        self.env = HanoiRobosuiteEnv(n_blocks=self.setting.n_blocks, task=self.setting.task, obs_mode="rgb",
                                     camera_size=camera_size, render_mode=render_mode,
                                     no_progress_limit=p.no_progress_limit, illegal_move=p.illegal_move,
                                     perturbation=dict(self.setting.perturbation) or None)
        self.render_mode = render_mode
        image = spaces.Box(0, 255, (camera_size, camera_size, 3), np.uint8)
        self.observation_space = spaces.Dict({"pixels": spaces.Dict({key: image for key in IMAGES}),
                                              "agent_pos": spaces.Box(-np.inf, np.inf, (8,), np.float32)})
        self.action_space = self.env.action_space
        self.task_description = END_TO_END_PROMPT  # lerobot-eval's task text (add_envs_task)
        self._steps = 0
        self._next_seed = 0

    def _observation(self, obs: dict[str, np.ndarray]) -> dict[str, Any]:
        return {"pixels": {key: obs[env_key] for key, env_key in IMAGES.items()}, "agent_pos": obs["state"]}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """The harness's episode of reset seed ``seed`` (None: the seed after the last one)."""
        from hanoi_env.benchmark.settings import SEED_SETS, episode_spec

        super().reset(seed=seed)
        seed = self._next_seed if seed is None else int(seed)
        if seed < 0:
            raise ValueError(f"seed must be >= 0, got {seed}")
        self._next_seed = seed + 1
        seed_set = "test" if seed >= SEED_SETS["test"] else "dev"
        index = seed - SEED_SETS[seed_set]
        spec = episode_spec(self.setting, self.start, index, self.protocol, seed_set)
        obs, info = self.env.reset(seed=spec.seed, options={**spec.reset_options(), **(options or {})})
        self.task_description = info["prompt"]
        self._steps = 0
        return self._observation(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._steps += 1
        if not terminated and self._steps >= self._max_episode_steps:
            truncated = True
            info["termination"] = info.get("termination") or "time_limit"
        return self._observation(obs), reward, terminated, truncated, info

    def render(self):
        return self.env.render()

    def close(self):
        self.env.close()
