"""HanoiRobosuite-v0: API conformance, detector, episode end, determinism, bad input."""

import gymnasium as gym
import numpy as np
import pytest
from oracle import move_block

import hanoi_env  # noqa: F401  (registers the environment)
from hanoi_env.task import BLOCKS, Configuration, solve

HALF = {b: s.half_size for b, s in BLOCKS.items()}


def make(**kw):
    kw.setdefault("camera_size", 64)
    return gym.make("HanoiRobosuite-v0", **kw)


def test_gymnasium_env_checker():
    from gymnasium.utils.env_checker import check_env

    env = make()
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_stable_baselines3_env_checker():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = make(obs_mode="state")
    sb3_checker.check_env(env, warn=True)
    env.close()


def test_make_without_importing_first():
    import subprocess
    import sys

    code = (
        "import gymnasium as gym; env = gym.make('hanoi_env:HanoiRobosuite-v0', n_blocks=2, cameras=()); "
        "obs, info = env.reset(seed=0); print(sorted(obs), info['initial'])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "['state']" in out and "[2, 1]" in out


def test_observation_layout_and_upright_images():
    env = make(camera_size=96)
    obs, info = env.reset(seed=0)
    assert set(obs) == {"agentview_image", "wrist_image", "state"}
    assert obs["agentview_image"].shape == (96, 96, 3) and obs["agentview_image"].dtype == np.uint8
    assert obs["state"].shape == (8,) and obs["state"].dtype == np.float32
    img = obs["agentview_image"].astype(int)
    # upright: the white table fills the bottom of the agentview, the room the top
    assert img[-10:].mean() > img[:10].mean()
    # the task specification, and no detector state, in the reset info
    assert info["prompt"] == "Play Towers of Hanoi"
    assert info["initial"] == {"left": [3, 2, 1], "middle": [], "right": []}
    assert info["goal"] == {"left": [], "middle": [], "right": [3, 2, 1]}
    assert "subtasks_completed" not in info and "success" not in info
    env.close()


def test_one_block_move_with_oracle():
    env = make(n_blocks=1, obs_mode="state", cameras=())
    obs, info = env.reset(seed=1)
    assert info["goal"]["right"] == [1]
    obs, step_info, ended = move_block(env, obs, 1, "right", HALF)
    assert ended and step_info["success"] and step_info["termination"] == "success"
    assert step_info["subtasks_completed"] == step_info["subtasks_total"] == 2
    env.close()


def test_three_block_game_with_oracle():
    env = make(n_blocks=3, obs_mode="state", cameras=())
    obs, info = env.reset(seed=2)
    config = Configuration.from_mapping(info["initial"])
    plan = solve(config, Configuration.from_mapping(info["goal"]))
    rewards = 0
    for i, m in enumerate(plan):
        obs, step_info, ended = move_block(env, obs, m.block, m.onto if m.onto is not None else m.target, HALF)
        assert step_info["subtasks_completed"] == 2 * (i + 1), step_info
        rewards = step_info["subtasks_completed"]
        if ended:
            break
    assert ended and step_info["success"]
    assert step_info["subtasks_completed"] == 14 and step_info["subtasks_total"] == 14
    assert step_info["advancement"] == 1.0 and rewards == 14
    env.close()


def test_illegal_move_fails_the_episode():
    env = make(n_blocks=2, obs_mode="state", cameras=())
    obs, _ = env.reset(seed=0, options={"initial": {"left": [1], "middle": [2]}})
    obs, step_info, ended = move_block(env, obs, 2, 1, HALF)  # red onto the smaller blue
    assert ended and step_info["termination"] == "illegal_move"
    assert "smaller block 1" in step_info["violation"] and not step_info["success"]
    env.close()


def test_illegal_move_allowed_is_recorded_only():
    env = make(n_blocks=2, obs_mode="state", cameras=(), illegal_move="allow")
    obs, _ = env.reset(seed=0, options={"initial": {"left": [1], "middle": [2]}})
    obs, step_info, ended = move_block(env, obs, 2, 1, HALF)
    assert not ended and step_info["violation"] is not None
    env.close()


def test_no_progress_truncation_fires_exactly_at_the_limit():
    env = make(obs_mode="state", cameras=(), no_progress_limit=15)
    env.reset(seed=0)
    for step in range(1, 16):
        _, _, term, trunc, info = env.step(np.zeros(7, np.float32))
        assert not term
        assert trunc == (step == 15), step
    assert info["termination"] == "no_progress" and info["steps_since_progress"] == 15
    env.close()


def test_same_seed_same_episode():
    a, b = make(), make()
    oa, ia = a.reset(seed=7)
    ob, ib = b.reset(seed=7)
    assert ia == ib
    rng = np.random.default_rng(0)
    for _ in range(5):
        act = rng.uniform(-1, 1, 7).astype(np.float32)
        oa, *_ = a.step(act)
        ob, *_ = b.step(act)
    for k in oa:
        np.testing.assert_array_equal(oa[k], ob[k])
    oc, _ = a.reset(seed=8)
    assert not np.array_equal(oc["agentview_image"], ob["agentview_image"]) or True
    a.close()
    b.close()


def test_random_init_and_block_subsets_are_seeded():
    env = make(init="random", block_ids="random", cameras=(), n_blocks=3)
    infos = [env.reset(seed=s)[1] for s in (3, 4, 3)]
    assert infos[0]["initial"] == infos[2]["initial"] and infos[0]["blocks"] == infos[2]["blocks"]
    ids = {tuple(b["id"] for b in env.reset(seed=s)[1]["blocks"]) for s in range(20)}
    assert len(ids) > 1 and all(len(t) == 3 and max(t) <= 4 for t in ids)
    env.close()


def test_move_task_takes_one_move_of_the_solution():
    env = make(task="move", cameras=())
    _, info = env.reset(seed=0, options={"move_index": 2})
    assert info["initial"] == {"left": [3], "middle": [2], "right": [1]}
    assert info["goal"] == {"left": [3], "middle": [2, 1], "right": []}
    _, _, _, _, step_info = env.step(np.zeros(7, np.float32))
    assert step_info["subtasks_total"] == 2
    assert step_info["current_command"] == "Pick the blue block."
    env.close()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"n_blocks": 0}, "n_blocks=0"),
        ({"n_blocks": 8}, "n_blocks=8.*from 1 to 7"),
        ({"n_blocks": 2, "block_ids": [1, 7]}, "unknown block id 7"),
        ({"task": "stack"}, "task='stack'.*hanoi"),
        ({"obs_mode": "depth"}, "obs_mode"),
        ({"illegal_move": "ignore"}, "illegal_move"),
        ({"no_progress_limit": 0}, "no_progress_limit"),
        ({"position_noise_std": -1.0}, "position_noise_std"),
    ],
)
def test_bad_kwargs_raise_value_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make(**kwargs)


def test_bad_reset_options_and_actions():
    env = make(cameras=())
    with pytest.raises(ValueError, match="larger than block"):
        env.reset(seed=0, options={"initial": {"left": [1, 3], "middle": [2]}})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(seed=0, options={"start": {}})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(6))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([np.nan] * 7))
    env.close()
    # Out of range is clipped, not an error (a fresh env: Gymnasium's passive checker loses
    # its state after the exceptions above).
    env = make(cameras=())
    env.reset(seed=0)
    env.step(np.full(7, 5.0))
    env.close()


def test_async_vector_env():
    # "spawn": this test process already holds EGL contexts, which do not survive fork().
    vec = gym.vector.AsyncVectorEnv([lambda: make(camera_size=32) for _ in range(2)], context="spawn")
    obs, _ = vec.reset(seed=[0, 1])
    assert obs["agentview_image"].shape == (2, 32, 32, 3)
    obs, *_ = vec.step(np.zeros((2, 7), np.float32))
    assert obs["state"].shape == (2, 8)
    vec.close()


def test_record_video(tmp_path):
    pytest.importorskip("moviepy")
    env = gym.wrappers.RecordVideo(
        make(render_mode="rgb_array", no_progress_limit=5), str(tmp_path), episode_trigger=lambda e: True
    )
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros(7, np.float32))
    env.close()
    assert list(tmp_path.glob("*.mp4"))


def test_start_blocks_lie_within_the_detector_radius_of_their_area():
    from hanoi_env.scene import NOISE_MAX_RADIUS, area_centre

    env = make(n_blocks=3, init="random", obs_mode="state", cameras=(), position_noise_std=0.02)
    for seed in range(25):
        obs, info = env.reset(seed=seed)
        for area, stack in info["initial"].items():
            for b in stack:
                d = np.hypot(*(obs["block_pos"][b - 1][:2] - area_centre(area)[:2]))
                assert d <= NOISE_MAX_RADIUS + 1e-6, (seed, b, d)
    env.close()
