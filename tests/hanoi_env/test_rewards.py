"""reward_mode: sparse (the detector's), dense (staged shaping towards the next move), normalized_dense."""

import gymnasium as gym
import numpy as np
import pytest

import hanoi_env  # noqa: F401  (registers the env)
from hanoi_env.expert import ScriptedExpert
from hanoi_env.rewards import STAGE, shaping
from hanoi_env.task import Configuration, Move

TOPS = {"left": np.array([0.0, -0.2, 0.8]), "middle": np.array([0.0, 0.0, 0.8]), "right": np.array([0.0, 0.2, 0.8])}


def expert_rewards(mode: str, seed: int = 3):
    env = gym.make("HanoiRobosuite-v0", n_blocks=2, obs_mode="state", reward_mode=mode)
    try:
        obs, info = env.reset(seed=seed)
        expert = ScriptedExpert.from_reset_info(info)
        rewards, infos = [], []
        terminated = truncated = False
        while not (terminated or truncated):
            obs, r, terminated, truncated, step_info = env.step(expert.act(obs))
            rewards.append(r)
            infos.append(step_info)
        return np.array(rewards), infos
    finally:
        env.close()


def test_sparse_is_the_default_and_counts_sub_tasks():
    rewards, infos = expert_rewards("sparse")
    assert infos[-1]["success"] and rewards.sum() == infos[-1]["subtasks_completed"] == 6
    assert set(np.unique(rewards)) <= {0.0, 1.0}


def test_dense_rises_through_the_stages_of_each_move():
    sparse, _ = expert_rewards("sparse")
    dense, _ = expert_rewards("dense")
    assert len(dense) == len(sparse)  # the same episode: the reward does not change the dynamics
    shaped = dense - sparse
    assert np.all((shaped >= 0) & (shaped <= 1.0 + 1e-9))
    # before the first pick counts: reach only (at most one stage)
    first_pick = int(np.argmax(sparse > 0))
    assert shaped[:first_pick].max() <= STAGE + 1e-9 and shaped[first_pick - 1] > 0.8 * STAGE
    # while the block is carried over its target, all four stages are nearly full
    first_place = first_pick + 1 + int(np.argmax(sparse[first_pick + 1:] > 0))
    assert shaped[first_pick:first_place].max() > 0.9


def test_normalized_dense_is_dense_over_two_in_zero_one():
    dense, _ = expert_rewards("dense")
    normalized, _ = expert_rewards("normalized_dense")
    assert np.all((normalized >= 0) & (normalized <= 1))
    assert np.allclose(normalized, np.clip(dense / 2, 0, 1))


def test_shaping_stages_by_hand():
    config = Configuration.from_mapping({"left": [2, 1]})
    move = Move(1, "left", "right", None)
    grip = np.array([0.0, -0.2, 0.9])
    block_at_rest = {1: np.array([0.0, -0.2, 0.8 + 0.045 + 0.02]), 2: np.array([0.0, -0.2, 0.8225])}
    far = shaping(move, config, grip + np.array([0.3, 0, 0]), block_at_rest, set(), TOPS)
    near = shaping(move, config, block_at_rest[1], block_at_rest, set(), TOPS)
    assert 0 < far < near == pytest.approx(STAGE)
    assert shaping(move, config, grip, block_at_rest, {1}, TOPS) == pytest.approx(2 * STAGE)  # held, not lifted
    lifted = {1: block_at_rest[1] + np.array([0, 0, 0.03]), 2: block_at_rest[2]}  # cleared the stack by CLEARANCE
    assert shaping(move, config, grip, lifted, {1}, TOPS) == pytest.approx(3 * STAGE + STAGE * (1 - np.tanh(4)))
    over = {1: np.array([0.0, 0.2, lifted[1][2]]), 2: block_at_rest[2]}
    assert shaping(move, config, grip, over, {1}, TOPS) == pytest.approx(4 * STAGE)
    assert shaping(move, config, grip, block_at_rest, {2}, TOPS) < STAGE  # the wrong block: reach only
    assert shaping(None, config, grip, block_at_rest, set(), TOPS) == 0.0


def test_bad_reward_mode_is_named():
    with pytest.raises(ValueError, match=r"reward_mode='shaped' is not valid; choose one of \['sparse', 'dense'"):
        gym.make("HanoiRobosuite-v0", reward_mode="shaped")
