"""Six and seven blocks: the scene, the detector, the expert, the settings and their step caps."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import hanoi_env
from hanoi_env.appearance import block_texture_path
from hanoi_env.benchmark.protocols import PROTOCOLS, describe_protocol
from hanoi_env.benchmark.results import ResultsWriter, header_differences, make_header
from hanoi_env.benchmark.run.runner import EnvConfig
from hanoi_env.benchmark.settings import SETTINGS, episode_specs, get_setting
from hanoi_env.collect.writer import build_frame, dataset_features
from hanoi_env.expert import ScriptedExpert
from hanoi_env.task import BLOCKS, Configuration, InvalidConfigurationError, model_block_count


def make(n_blocks, **kw):
    return gym.make("HanoiRobosuite-v0", n_blocks=n_blocks, max_episode_steps=-1, **kw)


def test_blocks_six_and_seven_continue_the_size_series_in_new_hues():
    halves = [BLOCKS[b].half_size for b in sorted(BLOCKS)]
    assert sorted(BLOCKS) == list(range(1, 8))
    assert np.allclose(np.diff(halves), 0.0025) and halves[-1] == 0.035
    assert 2 * halves[-1] < 0.079  # the Panda's pads are 7.9 cm apart fully open
    assert len({b.colour for b in BLOCKS.values()}) == 7
    assert (BLOCKS[6].colour, BLOCKS[7].colour) == ("orange", "cyan")
    assert all(block_texture_path(b).is_file() for b in BLOCKS)
    assert [model_block_count(n) for n in range(1, 8)] == [5, 5, 5, 5, 5, 6, 7]


@pytest.mark.parametrize("n_blocks", [6, 7])
def test_the_tower_stands_for_2000_idle_steps_and_counts_every_subtask(n_blocks):
    env = make(n_blocks, obs_mode="state", no_progress_limit=2500)
    try:
        obs, _ = env.reset(seed=3)
        assert obs["block_pos"].shape == (n_blocks, 3) and obs["blocks_present"].tolist() == [1] * n_blocks
        start = obs["block_pos"].copy()
        idle = np.array([0, 0, 0, 0, 0, 0, -1], np.float32)
        for _ in range(2000):
            obs, _, terminated, truncated, step_info = env.step(idle)
            assert not (terminated or truncated)
        # every block where it began (within 2 mm), still a tower in size order on the left area
        assert np.abs(obs["block_pos"] - start).max() < 0.002
        assert step_info["symbolic_state"] == {"left": list(range(n_blocks, 0, -1)), "middle": [], "right": []}
        assert step_info["subtasks_total"] == {6: 126, 7: 254}[n_blocks]
        assert step_info["violation"] is None
    finally:
        env.close()


def test_up_to_five_blocks_the_scene_and_observations_are_unchanged():
    env = make(3, obs_mode="state", goal_in_obs=True)
    try:
        assert env.observation_space["block_pos"].shape == (5, 3) and env.observation_space["goal"].shape == (5,)
        assert env.unwrapped.scene.n_model_blocks == 5 and sorted(env.unwrapped.scene.blocks) == [1, 2, 3, 4, 5]
        with pytest.raises(InvalidConfigurationError, match=r"block 6 needs n_blocks >= 6"):
            env.reset(seed=0, options={"initial": {"left": [6, 2, 1]}, "goal": {"right": [6, 2, 1]}})
    finally:
        env.close()
    with pytest.raises(ValueError, match=r"unknown block id 7 for n_blocks=3; valid ids are \[1, 2, 3, 4, 5\]"):
        make(3, block_ids=[1, 2, 7])
    with pytest.raises(ValueError, match="choose an integer from 1 to 7"):
        make(8)


def test_the_expert_grasps_and_stacks_the_largest_blocks():
    env = make(7, obs_mode="state")
    try:
        for initial, goal in (({"left": [7]}, {"right": [7]}), ({"left": [6], "middle": [7]}, {"middle": [7, 6]})):
            obs, info = env.reset(seed=1, options={"initial": initial, "goal": goal})
            expert = ScriptedExpert.from_reset_info(info)
            step_info = {}
            while not expert.done:
                obs, _, terminated, truncated, step_info = env.step(expert.act(obs))
                if terminated or truncated:
                    break
            assert step_info["success"], (initial, goal, step_info)
    finally:
        env.close()


def test_collections_of_six_and_seven_blocks_have_a_row_per_block():
    for rows in (5, 7):
        features = dataset_features(64, video=False, labels=True, block_rows=rows)
        assert features["label.block_pos"]["shape"] == (3 * rows,)
        assert features["label.block_grasped"]["names"][-1] == f"block{rows}"
        assert features["observation.symbolic_state"]["shape"] == (rows,)
    obs = {"agentview_image": np.zeros((8, 8, 3), np.uint8), "wrist_image": np.zeros((8, 8, 3), np.uint8),
           "state": np.zeros(8), "block_pos": np.ones((7, 3)), "blocks_present": np.ones(7, np.int8)}
    frame = build_frame(obs, np.zeros(7), "t", 0, 0, [0] * 7, grasped={7}, labels=True)
    assert frame["label.block_pos"].shape == (21,) and frame["label.block_grasped"].tolist() == [0] * 6 + [1]


# -- settings and the scaled cap ----------------------------------------------------------------


def test_larger_games_get_the_papers_steps_per_move():
    paper = PROTOCOLS["paper"]
    caps = {name: paper.episode_cap(s.n_blocks) for name, s in SETTINGS.items() if not s.perturbation}
    assert caps == {"move": 7050, "hanoi3": 7050, "hanoi4": 7050, "hanoi5": 14570, "hanoi6": 29610, "hanoi7": 59690}
    assert all(caps[f"hanoi{n}"] == 470 * (2**n - 1) for n in (5, 6, 7))  # 7050 / 15 steps per move
    assert PROTOCOLS["strict"].episode_cap(7) is None
    assert [hanoi_env.scaled_step_cap(n) for n in (4, 5, 7)] == [7050, 14570, 59690]
    req = type("Req", (), {"obs_mode": "rgb", "cameras": ("agentview_image",)})()
    assert EnvConfig.for_agent(get_setting("hanoi6"), req).max_episode_steps == 29610
    assert "scaled by the tower's optimal moves beyond 15 (14570 for 5 blocks)" in describe_protocol(paper.to_dict())
    (spec,) = episode_specs("hanoi7", "tower", 1)
    assert spec.optimal_moves == 127 and spec.blocks == tuple(range(1, 8))
    assert {s.blocks for s in episode_specs("hanoi6", "random", 5)} == {tuple(range(1, 7))}


def test_a_file_from_before_the_scaled_cap_resumes_only_where_its_cap_is_todays(tmp_path):
    old_protocol = {k: v for k, v in PROTOCOLS["paper"].to_dict().items() if k != "cap_reference_moves"}

    def header(n_blocks, cap, protocol):
        name = f"hanoi{n_blocks}"
        return make_header(agent={"name": "random", "label": "random"}, setting={"name": name, "start": "tower"},
                           key=name, env={"n_blocks": n_blocks, "max_episode_steps": cap},
                           limits={"max_steps": None, "max_seconds": None}, base_seed=0,
                           specs=episode_specs(name, "tower", 1), protocol=protocol)

    now = PROTOCOLS["paper"].to_dict()
    assert header_differences(header(4, 7050, old_protocol), header(4, 7050, now)) == []
    assert header_differences(header(5, 7050, old_protocol), header(5, 14570, now)) == \
        ["env.max_episode_steps: file 7050 vs this run 14570"]
    other = dataclasses.replace(PROTOCOLS["paper"], cap_reference_moves=7).to_dict()
    assert header_differences(header(4, 7050, now), header(4, 7050, other))  # a recorded rule is compared
    ResultsWriter(tmp_path / "r.jsonl", header(4, 7050, old_protocol)).close()
    ResultsWriter(tmp_path / "r.jsonl", header(4, 7050, now), resume=True).close()


def test_lerobot_eval_gets_the_settings_cap():
    pytest.importorskip("lerobot")
    from hanoi_env.lerobot_plugin import HanoiEnv

    assert HanoiEnv(task="hanoi6").episode_length == 29610
    assert HanoiEnv(task="hanoi3").episode_length == 7050
    assert HanoiEnv(task="hanoi7", episode_length=100).episode_length == 100


def test_a_seven_block_start_holds_the_whole_tower():
    env = make(7, obs_mode="state")
    try:
        obs, info = env.reset(seed=1_000_000)
        start = Configuration.from_mapping(info["initial"])
        assert start == Configuration.tower(list(range(1, 8)), "left")
        z = obs["block_pos"][:, 2]
        assert np.all(np.diff(z[::-1]) > 0)  # block 7 at the bottom, block 1 on top
        # MuJoCo's soft contacts: each of the 7 sinks by under a millimetre
        assert z[0] == pytest.approx(0.8 + sum(2 * BLOCKS[b].half_size for b in range(2, 8)) + 0.02, abs=0.007)
    finally:
        env.close()
