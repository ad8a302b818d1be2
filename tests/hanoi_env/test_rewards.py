"""reward_mode: sparse (the detector's), dense (potential-based staged shaping), normalized_dense."""

import gymnasium as gym
import numpy as np
import pytest

import hanoi_env  # noqa: F401  (registers the env)
from hanoi_env.expert import ScriptedExpert
from hanoi_env.rewards import STAGE, shaping
from hanoi_env.spec import GRIPPER, GRIPPER_CLOSE, GRIPPER_OPEN
from hanoi_env.task import Configuration, Move

GAMMA = 0.99
TOPS = {"left": np.array([0.0, -0.2, 0.8]), "middle": np.array([0.0, 0.0, 0.8]), "right": np.array([0.0, 0.2, 0.8])}


def expert_rewards(mode: str, seed: int = 3, n_blocks: int = 2, **kwargs):
    env = gym.make("HanoiRobosuite-v0", n_blocks=n_blocks, obs_mode="state", reward_mode=mode, **kwargs)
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


def discounted(rewards, gamma: float = GAMMA) -> float:
    return float(np.sum(np.asarray(rewards) * gamma ** np.arange(len(rewards))))


def test_sparse_is_the_default_and_counts_sub_tasks():
    rewards, infos = expert_rewards("sparse")
    assert infos[-1]["success"] and rewards.sum() == infos[-1]["subtasks_completed"] == 6
    assert set(np.unique(rewards)) <= {0.0, 1.0}


def test_dense_is_the_sparse_reward_plus_a_difference_of_potentials():
    sparse, _ = expert_rewards("sparse")
    dense, infos = expert_rewards("dense", shaping_gamma=GAMMA)
    assert len(dense) == len(sparse)  # the same episode: the reward does not change the dynamics
    phi = np.array([i["shaping_potential"] for i in infos])
    # phi before the first step is the episode's start: recover it from the first reward
    phi0 = GAMMA * phi[0] - (dense[0] - sparse[0])
    before = np.concatenate([[phi0], phi[:-1]])
    assert np.allclose(dense - sparse, GAMMA * phi - before)
    # the shaping telescopes: its discounted sum is gamma**T phi(s_T) - phi(s_0)
    assert discounted(dense - sparse) == pytest.approx(GAMMA ** len(dense) * phi[-1] - phi0)
    assert 0 <= phi0 < STAGE and phi[-1] == pytest.approx(3.0)  # 3 moves done, solved


def test_potential_rises_through_the_stages_of_each_move():
    _, infos = expert_rewards("dense", shaping_gamma=1.0)
    sub = np.array([i["subtasks_completed"] for i in infos])
    stages = np.array([i["shaping_potential"] for i in infos]) - sub // 2  # minus the moves done
    assert np.all((stages >= -1e-9) & (stages <= 1.0 + 1e-9))
    first_pick = int(np.argmax(sub > 0))
    first_place = int(np.argmax(sub > 1))
    # before the first pick counts: reach only (at most one stage), nearly full just before it
    assert stages[:first_pick].max() <= STAGE + 1e-9 and stages[first_pick - 1] > 0.8 * STAGE
    # while the block is carried over its target, all four stages are nearly full
    assert stages[first_pick:first_place].max() > 0.9
    # after the placement the next move starts again from reach: phi is continuous across it
    phi = stages + sub // 2
    assert abs(phi[first_place] - phi[first_place - 1]) < 0.3
    # along the expert's whole game phi never falls back: lowering and letting go lose nothing
    assert (np.maximum.accumulate(phi) - phi).max() < 0.05


def test_hovering_over_the_target_is_worth_less_than_placing():
    """Success ends the episode, so a reward paid per step near the goal would make hovering
    with the block over its target (until the no-progress limit) beat letting go."""
    gamma = GAMMA
    finish, infos = expert_rewards("dense", n_blocks=1, shaping_gamma=gamma)
    assert infos[-1]["success"]
    env = gym.make("HanoiRobosuite-v0", n_blocks=1, obs_mode="state", reward_mode="dense", shaping_gamma=gamma)
    try:
        obs, info = env.reset(seed=3)
        expert = ScriptedExpert.from_reset_info(info)
        hover, closed, truncated = [], False, False
        while True:  # the expert up to the step it would open the gripper over the target
            action = expert.act(obs)
            closed = closed or action[GRIPPER] == GRIPPER_CLOSE
            if closed and action[GRIPPER] == GRIPPER_OPEN:
                break
            obs, r, terminated, truncated, _ = env.step(action)
            hover.append(r)
        still = np.zeros_like(action)
        still[GRIPPER] = GRIPPER_CLOSE
        while not truncated:  # then hold it there
            obs, r, terminated, truncated, step_info = env.step(still)
            assert not terminated
            hover.append(r)
        assert step_info["termination"] == "no_progress" and step_info["subtasks_completed"] == 1
    finally:
        env.close()
    assert discounted(finish, gamma) > discounted(hover, gamma)


def test_normalized_dense_is_dense_over_two_clipped():
    dense, _ = expert_rewards("dense")
    normalized, _ = expert_rewards("normalized_dense")
    assert np.all((normalized >= -1) & (normalized <= 1))
    assert np.allclose(normalized, np.clip(dense / 2, -1, 1))


@pytest.mark.parametrize("gamma", [0.0, 1.5, "0.9", True])
def test_bad_shaping_gamma_is_named(gamma):
    with pytest.raises(ValueError, match=r"shaping_gamma=.* must be a number in \(0, 1\]"):
        gym.make("HanoiRobosuite-v0", reward_mode="dense", shaping_gamma=gamma)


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
    low_over = {1: np.array([0.0, 0.2, 0.8 + 0.02]), 2: block_at_rest[2]}  # lowered onto the target
    assert shaping(move, config, grip, low_over, {1}, TOPS) == pytest.approx(4 * STAGE)
    assert shaping(move, config, grip, low_over, set(), TOPS) == pytest.approx(4 * STAGE)  # let go there
    dropped = {1: np.array([0.0, 0.1, 0.82]), 2: block_at_rest[2]}  # let go on the way
    assert shaping(move, config, dropped[1], dropped, set(), TOPS) == pytest.approx(STAGE)  # reach only
    assert shaping(move, config, grip, block_at_rest, {2}, TOPS) < STAGE  # the wrong block: reach only
    assert shaping(None, config, grip, block_at_rest, set(), TOPS) == 0.0


def test_bad_reward_mode_is_named():
    with pytest.raises(ValueError, match=r"reward_mode='shaped' is not valid; choose one of \['sparse', 'dense'"):
        gym.make("HanoiRobosuite-v0", reward_mode="shaped")
