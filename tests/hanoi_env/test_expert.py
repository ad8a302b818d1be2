"""The scripted expert: solves games through the action interface and annotates its steps."""

import itertools

import gymnasium as gym
import pytest

import hanoi_env  # noqa: F401
from hanoi_env.expert import ScriptedExpert
from hanoi_env.task import Configuration


def run(env, seed, options=None):
    obs, info = env.reset(seed=seed, options=options)
    expert = ScriptedExpert.from_reset_info(info)
    annotations, step_info = [], {}
    terminated = truncated = False
    while not (terminated or truncated or expert.done):
        action = expert.act(obs)
        annotations.append(expert.annotation)
        obs, _, terminated, truncated, step_info = env.step(action)
    return expert, annotations, step_info


def test_expert_solves_random_three_block_game_and_annotates():
    env = gym.make("HanoiRobosuite-v0", n_blocks=3, init="random", obs_mode="state", cameras=())
    expert, anns, info = run(env, seed=11)
    assert info["success"] and info["subtasks_completed"] == info["subtasks_total"] == 2 * len(expert.plan)
    # sub-task indices rise 0, 1, 2, ... through the step stream, never back
    idx = [a.subtask_index for a in anns if a is not None]
    assert idx[0] == 0 and idx[-1] == 2 * len(expert.plan) - 1
    assert all(b - a in (0, 1) for a, b in itertools.pairwise(idx))
    assert len(expert.move_log) == len(expert.plan)
    for rec, nxt in zip(expert.move_log, expert.move_log[1:], strict=False):
        assert rec.after == nxt.before and rec.place_steps[1] <= nxt.pick_steps[0] + 1
    assert expert.move_log[-1].after == Configuration.from_mapping(info["symbolic_state"])
    env.close()


def test_expert_needs_privileged_observations():
    env = gym.make("HanoiRobosuite-v0", n_blocks=1, cameras=())
    obs, info = env.reset(seed=0)
    with pytest.raises(ValueError, match="obs_mode='state'"):
        ScriptedExpert.from_reset_info(info).act(obs)
    env.close()
