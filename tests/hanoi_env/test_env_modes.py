"""What obs_mode, the registration's episode cap and a forked vector env do (no silent footguns)."""

import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest

import hanoi_env  # noqa: F401  (registers the env)
from hanoi_env.registration import PAPER_MAX_EPISODE_STEPS

IMAGES = {"agentview_image", "wrist_image"}
PRIVILEGED = {"block_pos", "block_quat", "blocks_present"}


def test_state_mode_renders_nothing():
    env = gym.make("HanoiRobosuite-v0", n_blocks=1, obs_mode="state")
    try:
        assert set(env.observation_space.spaces) == {"state", *PRIVILEGED}
        obs, _ = env.reset(seed=0)
        obs, *_ = env.step(np.zeros(7, np.float32))
        assert set(obs) == {"state", *PRIVILEGED}
        assert env.unwrapped._renderer is None  # no camera, no GL context
    finally:
        env.close()


def test_state_mode_with_cameras_names_the_mode_that_has_both():
    with pytest.raises(ValueError, match=r"obs_mode='state' renders no camera.*obs_mode='rgb\+state'"):
        gym.make("HanoiRobosuite-v0", n_blocks=1, obs_mode="state", cameras=("wrist_image",))


def test_rgb_plus_state_has_images_and_block_poses():
    env = gym.make("HanoiRobosuite-v0", n_blocks=1, obs_mode="rgb+state", camera_size=32)
    try:
        obs, _ = env.reset(seed=0)
        assert set(obs) == {"state", *IMAGES, *PRIVILEGED}
        assert obs["agentview_image"].shape == (32, 32, 3) and obs["blocks_present"][0] == 1
    finally:
        env.close()


def test_rgb_mode_is_unchanged():
    env = gym.make("HanoiRobosuite-v0", n_blocks=1, camera_size=32)
    try:
        assert set(env.observation_space.spaces) == {"state", *IMAGES}
    finally:
        env.close()


def test_bad_obs_mode_lists_the_three():
    with pytest.raises(ValueError, match=r"choose one of \['rgb', 'state', 'rgb\+state'\]"):
        gym.make("HanoiRobosuite-v0", obs_mode="pixels")


def test_registration_caps_episodes_at_the_papers_horizon():
    assert gym.spec("HanoiRobosuite-v0").max_episode_steps == PAPER_MAX_EPISODE_STEPS == 7050
    env = gym.make("HanoiRobosuite-v0", n_blocks=1, obs_mode="state", max_episode_steps=3)
    try:
        env.reset(seed=0)
        truncated = [env.step(np.zeros(7, np.float32))[3] for _ in range(3)]
        assert truncated == [False, False, True]
    finally:
        env.close()
    uncapped = gym.make("HanoiRobosuite-v0", n_blocks=1, obs_mode="state", max_episode_steps=-1)
    assert not any(isinstance(w, gym.wrappers.TimeLimit) for w in _wrappers(uncapped))
    uncapped.close()


def _wrappers(env):
    while isinstance(env, gym.Wrapper):
        yield env
        env = env.env


def test_forked_vector_env_after_rendering_fails_at_once():
    # Gymnasium's AsyncVectorEnv forks by default on Linux; after the parent rendered, a
    # forked child's EGL would wait forever. It must fail, naming the fix, within seconds.
    code = textwrap.dedent("""
        import gymnasium as gym
        import hanoi_env
        make = lambda: gym.make("HanoiRobosuite-v0", n_blocks=1, camera_size=32)
        env = make(); env.reset(seed=0); env.close()   # this process has rendered
        vec = gym.vector.AsyncVectorEnv([make, make])   # the default context: fork
        try:
            vec.reset(seed=0)
        except Exception as e:
            print("ERROR", type(e).__name__, e)
        else:
            print("NO ERROR")
        vec.close(terminate=True)
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=240)
    assert "ERROR ForkedAfterRenderingError" in r.stdout, (r.stdout, r.stderr[-2000:])
    assert "context='spawn'" in r.stdout
