"""``lerobot-eval`` on ``HanoiRobosuite-v0`` under the paper's protocol (``hanoi-env[lerobot]``).

LeRobot 0.4.4 finds environments outside its tree through ``--env.discover_packages_path``:
it imports the named package, which registers an ``EnvConfig`` subclass (here ``hanoi``)
and a Gymnasium id (``HanoiLeRobot-v0``). Any LeRobot policy trained on a hanoi-env
collection then runs as::

    lerobot-eval --env.discover_packages_path=hanoi_env.lerobot_plugin --env.type=hanoi \\
        --env.task=hanoi3 --policy.path=OUT/checkpoints/last/pretrained_model \\
        --eval.n_episodes=10 --eval.batch_size=1 --seed=1000000 --output_dir=outputs/eval

``--env.task`` is a ``hanoi-bench`` setting (``move``, ``hanoi3`` ... ``hanoi7``);
``--env.start`` ``tower`` or ``random``; ``--env.protocol`` ``paper`` (default: a random 3 of
blocks 1-4 per episode seed, illegal moves recorded and played on, 750 steps without
progress, 7050 steps at most up to 4 blocks, scaled beyond) or ``strict``;
``--env.episode_length`` another step cap; ``--env.observation_size`` the cameras' side
(the collection's ``--camera-size``). Episode ``i`` of ``lerobot-eval --seed S`` is the
harness's episode of reset seed ``S + i`` (index ``S + i`` within its seed set), so
``--seed 1000000`` plays ``hanoi-bench run --seed-set test``'s episodes and ``--seed 0`` the
development ones, the same starts and goals (:mod:`hanoi_env.lerobot_plugin.env`). The
policy sees the collection's feature names: ``observation.images.image`` (agentview),
``observation.images.wrist_image``, ``observation.state`` (8 values) and the task text
(the env's prompt, "Play Towers of Hanoi": the end-to-end setting; a planner-guided
policy needs ``hanoi-bench`` and its planner). Success is the evaluation detector's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE

from hanoi_env.spec import CONTROL_FREQ

__all__ = ["GYM_ID", "HanoiEnv"]

GYM_ID = "HanoiLeRobot-v0"
IMAGE_FEATURES = {"pixels/image": f"{OBS_IMAGES}.image", "pixels/wrist_image": f"{OBS_IMAGES}.wrist_image"}


@EnvConfig.register_subclass("hanoi")
@dataclass
class HanoiEnv(EnvConfig):
    """``--env.type=hanoi``: a hanoi-bench setting of ``HanoiRobosuite-v0`` for ``lerobot-eval``."""

    task: str | None = "hanoi3"
    fps: int = CONTROL_FREQ  # the env's control rate
    start: str = "tower"
    protocol: str = "paper"
    observation_size: int = 256
    episode_length: int | None = None  # steps lerobot-eval runs at most; None: the protocol's cap of the setting
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from hanoi_env.lerobot_plugin.env import check_arguments, default_episode_length

        if self.episode_length is None:
            self.episode_length = default_episode_length(self.task, self.protocol)
        check_arguments(self.task, self.start, self.protocol, self.observation_size, self.episode_length)
        size = (self.observation_size, self.observation_size, 3)
        self.features = {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(7,)),
                         "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(8,)),
                         **{key: PolicyFeature(type=FeatureType.VISUAL, shape=size) for key in IMAGE_FEATURES}}
        self.features_map = {ACTION: ACTION, "agent_pos": OBS_STATE, **IMAGE_FEATURES}

    @property
    def package_name(self) -> str:
        return __name__

    @property
    def gym_id(self) -> str:
        return GYM_ID

    @property
    def gym_kwargs(self) -> dict:
        return {"setting": self.task, "start": self.start, "protocol": self.protocol,
                "camera_size": self.observation_size, "episode_length": self.episode_length}


if GYM_ID not in gym.registry:
    # no max_episode_steps and no order enforcing: lerobot-eval reads `_max_episode_steps` and
    # `task_description` off the object gym.make returns, which Gymnasium's wrappers do not forward
    gym.register(id=GYM_ID, entry_point="hanoi_env.lerobot_plugin.env:make_env", order_enforce=False,
                 disable_env_checker=True)
