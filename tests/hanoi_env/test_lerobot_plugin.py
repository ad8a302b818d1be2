"""`lerobot-eval --env.type=hanoi`: LeRobot's evaluation of a LeRobot policy on the paper's episodes."""

import json
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("lerobot")

import gymnasium as gym
import torch

from hanoi_env.benchmark.settings import episode_spec, episode_specs
from hanoi_env.lerobot_plugin import GYM_ID, HanoiEnv
from hanoi_env.lerobot_plugin.env import LeRobotHanoiEnv

SIZE = 32


def test_config_maps_the_envs_observations_onto_the_collections_features():
    from lerobot.envs.utils import env_to_policy_features

    cfg = HanoiEnv(task="hanoi4", observation_size=SIZE)
    features = env_to_policy_features(cfg)
    assert {k: tuple(f.shape) for k, f in features.items()} == {
        "action": (7,), "observation.state": (8,), "observation.images.image": (3, SIZE, SIZE),
        "observation.images.wrist_image": (3, SIZE, SIZE)}
    assert cfg.type == "hanoi" and cfg.gym_id == GYM_ID and cfg.gym_kwargs["setting"] == "hanoi4"


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"task": "hanoi9"}, "--env.task='hanoi9' is not a hanoi-bench setting; choose one of"),
    ({"start": "middle"}, "--env.start='middle' is not valid; choose one of \\['tower', 'random'\\]"),
    ({"protocol": "easy"}, "--env.protocol='easy' is not valid"),
    ({"observation_size": 8}, "observation_size=8 must be an integer from 16 to 2048"),
])
def test_bad_env_options_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        HanoiEnv(**kwargs)


def test_seed_plays_the_harness_episode_of_that_seed():
    env = gym.make(GYM_ID, setting="hanoi3", start="random", camera_size=SIZE)
    try:
        assert isinstance(env, LeRobotHanoiEnv)  # nothing in between: lerobot-eval reads its attributes
        obs, info = env.reset(seed=1_000_003)
        spec = episode_specs("hanoi3", "random", 4, 0, "paper", "test")[3]
        assert spec == episode_spec("hanoi3", "random", 3, "paper", "test")
        assert (info["initial"], info["goal"]) == (spec.initial, spec.goal)
        assert set(obs) == {"pixels", "agent_pos"} and set(obs["pixels"]) == {"image", "wrist_image"}
        assert obs["pixels"]["image"].shape == (SIZE, SIZE, 3) and obs["agent_pos"].shape == (8,)
        assert env.task_description == "Play Towers of Hanoi" and env._max_episode_steps == 7050
        _, info = env.reset(seed=5)  # a development seed
        assert info["initial"] == episode_specs("hanoi3", "random", 6)[5].initial
        assert env.unwrapped.env.illegal_move == "allow"  # the paper protocol plays illegal moves on
    finally:
        env.close()


def test_episode_length_truncates():
    env = LeRobotHanoiEnv("move", camera_size=SIZE, episode_length=3)
    try:
        env.reset(seed=0)
        ends = [env.step(np.zeros(7, np.float32))[3] for _ in range(3)]
        assert ends == [False, False, True]
    finally:
        env.close()


def tiny_act(path, size: int = SIZE):
    """An untrained ACT built from config for the collection's features, saved as lerobot-train saves one."""
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.policies.factory import make_pre_post_processors

    image = PolicyFeature(type=FeatureType.VISUAL, shape=(3, size, size))
    cfg = ACTConfig(
        input_features={"observation.state": PolicyFeature(type=FeatureType.STATE, shape=(8,)),
                        "observation.images.image": image, "observation.images.wrist_image": image},
        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(7,))},
        chunk_size=10, n_action_steps=10, dim_model=32, n_heads=2, dim_feedforward=64, n_encoder_layers=1,
        n_decoder_layers=1, use_vae=False, pretrained_backbone_weights=None, device="cpu")
    torch.manual_seed(0)
    policy = ACTPolicy(cfg)
    stats = {"observation.state": {"mean": torch.zeros(8), "std": torch.ones(8)},
             "action": {"mean": torch.zeros(7), "std": torch.ones(7)},
             **{k: {"mean": torch.full((3, 1, 1), 0.5), "std": torch.full((3, 1, 1), 0.25)}
                for k in ("observation.images.image", "observation.images.wrist_image")}}
    pre, post = make_pre_post_processors(cfg, dataset_stats=stats)
    policy.save_pretrained(path)
    pre.save_pretrained(path)
    post.save_pretrained(path)


def test_lerobot_eval_runs_a_policy_on_the_papers_episodes(tmp_path):
    tiny_act(tmp_path / "policy")
    out = tmp_path / "eval"
    r = subprocess.run(
        [sys.executable, "-m", "lerobot.scripts.lerobot_eval", f"--policy.path={tmp_path / 'policy'}",
         "--policy.device=cpu", "--env.discover_packages_path=hanoi_env.lerobot_plugin", "--env.type=hanoi",
         "--env.task=move", f"--env.observation_size={SIZE}", "--env.episode_length=30", "--eval.n_episodes=1",
         "--eval.batch_size=1", "--seed=1000000", f"--output_dir={out}"],
        capture_output=True, text=True, timeout=540)
    assert r.returncode == 0, r.stderr[-3000:]
    info = json.loads((out / "eval_info.json").read_text())
    overall = info["overall"]
    assert overall["n_episodes"] == 1 and overall["pc_success"] == 0.0, overall
    videos = list((out / "videos").rglob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 0
