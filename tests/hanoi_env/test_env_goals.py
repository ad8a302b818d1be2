"""Goals and starts given to gym.make persist across resets (vector auto-resets too) and are stated."""

import gymnasium as gym
import numpy as np
import pytest

import hanoi_env  # noqa: F401  (registers the env)
from hanoi_env.task import END_TO_END_PROMPT, Configuration, InvalidConfigurationError, goal_prompt

MIDDLE = {"left": [], "middle": [3, 2, 1], "right": []}


def make(**kw):
    return gym.make("HanoiRobosuite-v0", obs_mode="state", **kw)


def test_goal_persists_and_a_reset_option_overrides_one_episode():
    env = make(n_blocks=3, goal="tower-middle", goal_in_obs=True)
    try:
        for seed in (0, 1):
            obs, info = env.reset(seed=seed)
            assert info["goal"] == MIDDLE and obs["goal"].tolist() == [2, 2, 2, 0, 0]
            assert info["initial"] == {"left": [3, 2, 1], "middle": [], "right": []}
        obs, info = env.reset(seed=2, options={"goal": {"right": [3, 2, 1]}})
        assert info["goal"]["right"] == [3, 2, 1] and obs["goal"].tolist() == [3, 3, 3, 0, 0]
        assert info["prompt"] == END_TO_END_PROMPT
        _, info = env.reset(seed=3)
        assert info["goal"] == MIDDLE
    finally:
        env.close()


def test_goal_and_initial_survive_vector_auto_resets():
    # SyncVectorEnv resets a finished sub-env itself (Gymnasium's next-step autoreset): the
    # goal must not fall back to the tower on the right
    goal = {"left": [], "middle": [2], "right": [1]}
    vec = gym.vector.SyncVectorEnv([lambda: make(n_blocks=2, goal=goal, initial="tower-left", no_progress_limit=2,
                                                 goal_in_obs=True)])
    try:
        obs, _ = vec.reset(seed=0)
        codes, ended = [obs["goal"][0].tolist()], 0
        for _ in range(7):  # two episodes of 2 steps, each followed by an autoreset step
            obs, _, terminated, truncated, _ = vec.step(np.zeros((1, 7), np.float32))
            codes.append(obs["goal"][0].tolist())
            ended += int(terminated[0] or truncated[0])
        assert ended >= 2
        assert all(code == [3, 2, 0, 0, 0] for code in codes), codes
        assert vec.envs[0].unwrapped._task_spec["initial"] == {"left": [2, 1], "middle": [], "right": []}
    finally:
        vec.close()


def test_prompt_states_a_goal_other_than_the_papers():
    env = make(n_blocks=3, goal=MIDDLE)
    try:
        _, info = env.reset(seed=0)
        assert info["prompt"] == ("Play Towers of Hanoi: the green block in the middle area, the red block on the "
                                  "green block, the blue block on the red block.")
    finally:
        env.close()
    default = make(n_blocks=3)
    try:
        assert default.reset(seed=0)[1]["prompt"] == END_TO_END_PROMPT
    finally:
        default.close()
    move = make(n_blocks=3, task="move")
    try:
        assert move.reset(seed=0)[1]["prompt"] == END_TO_END_PROMPT  # its goal is one move of the plan
    finally:
        move.close()


def test_goal_prompt_of_split_stacks():
    goal = Configuration.from_mapping({"left": [2], "middle": [], "right": [3, 1]})
    assert goal_prompt(goal) == ("Play Towers of Hanoi: the red block in the left area, the green block in the "
                                 "right area, the blue block on the green block.")
    assert goal_prompt(Configuration.tower([1, 2], "right")) == END_TO_END_PROMPT


@pytest.mark.parametrize(("kwargs", "error", "message"), [
    ({"goal": "tower-top"}, ValueError, r"goal='tower-top' is not valid; choose one of \['tower-left'"),
    ({"goal": {"right": [2, 1]}}, InvalidConfigurationError, "goal holds 2 blocks"),
    ({"initial": {"left": [4, 2, 1]}}, InvalidConfigurationError, r"initial holds blocks \[1, 2, 4\], but block_ids"),
    ({"goal": {"up": [3, 2, 1]}}, InvalidConfigurationError, "unknown area"),
    ({"task": "move", "goal": "tower-middle"}, ValueError, "task='move' draws each episode's initial and goal"),
    ({"goal_in_obs": 1}, ValueError, "goal_in_obs=1 must be True or False"),
])
def test_bad_goal_arguments_are_named(kwargs, error, message):
    with pytest.raises(error, match=message):
        make(n_blocks=3, **kwargs)


def test_a_start_equal_to_the_goal_is_refused():
    env = make(n_blocks=3, initial="tower-right")
    try:
        with pytest.raises(InvalidConfigurationError, match="nothing to play"):
            env.reset(seed=0)
    finally:
        env.close()
