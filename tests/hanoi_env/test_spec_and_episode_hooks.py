"""hanoi_env.spec is what the env does; the episode loop's hooks see every step; figure provenance."""

import gymnasium as gym
import numpy as np
import pytest

import hanoi_env  # noqa: F401
from hanoi_env import spec
from hanoi_env.benchmark.agents import AgentRequirements, RandomAgent
from hanoi_env.benchmark.report.aggregate import _weakest
from hanoi_env.benchmark.run.episode import EpisodeLimits, play_episode, run_episode
from hanoi_env.benchmark.run.runner import EnvConfig
from hanoi_env.benchmark.settings import episode_specs


@pytest.fixture(scope="module")
def env():
    e = gym.make("HanoiRobosuite-v0", n_blocks=3, obs_mode="rgb+state", camera_size=32, max_episode_steps=-1)
    try:
        yield e
    finally:
        e.close()


def test_the_spec_describes_the_env(env):
    base = env.unwrapped
    assert base.metadata["render_fps"] == spec.CONTROL_FREQ
    assert base.cameras == spec.CAMERA_KEYS
    assert env.action_space.shape == (spec.ACTION_SIZE,)
    assert env.observation_space["state"].shape == (spec.STATE_SIZE,)
    obs, _ = env.reset(seed=0)
    assert set(spec.CAMERA_KEYS) <= set(obs)
    eef = base.scene.sim.data.site_xpos[base.scene.eef_site_id]
    np.testing.assert_allclose(obs["state"][spec.EEF_POS], eef, atol=1e-5)
    assert 0.07 < spec.finger_aperture(obs["state"]) < 0.09  # open at the start
    for _ in range(15):
        obs, *_ = env.step(np.r_[np.zeros(6), spec.GRIPPER_CLOSE])
    assert spec.finger_aperture(obs["state"]) < 0.01  # closed on nothing


def test_the_spec_checks_name_the_bad_value():
    with pytest.raises(ValueError, match=r"action must have shape \(7,\), got shape \(6,\)"):
        spec.check_action(np.zeros(6))
    with pytest.raises(ValueError, match="NaN or inf"):
        spec.check_action([0, 0, 0, 0, 0, 0, np.nan])
    with pytest.raises(ValueError, match="camera_size=8 must be an integer from 16 to 2048"):
        spec.check_camera_size(8)
    with pytest.raises(KeyError, match="size"):
        spec.check_camera_size(True, "size", KeyError)
    assert spec.check_camera_size(np.int64(64)) == 64


def test_the_physics_fingerprint_is_the_start_state(env):
    env.reset(seed=3)
    a = env.unwrapped.physics_fingerprint()
    env.reset(seed=3)
    assert env.unwrapped.physics_fingerprint() == a
    assert sorted(a["block_pos"]) == [str(b) for b in sorted(env.unwrapped._active)]
    env.reset(seed=4)
    assert env.unwrapped.physics_fingerprint()["sha256"] != a["sha256"]


class Recorder:
    def __init__(self):
        self.calls = []

    def start(self, obs, command):
        self.calls.append(("start", command))

    def step(self, obs, info):
        self.calls.append(("step", info["steps_since_progress"]))

    def end(self):
        self.calls.append(("end",))


class FailsAtStep3(RandomAgent):
    def act(self, observation, command=None):
        self.n = getattr(self, "n", 0) + 1
        if self.n == 3:
            raise RuntimeError("boom")
        return super().act(observation)


def test_hooks_see_the_start_every_step_and_the_end_even_after_an_agent_error():
    spec_ = episode_specs("hanoi3", "tower", 1)[0]
    config = EnvConfig(3, "hanoi", "state", (), 32, illegal_move="allow")
    env = config.make()
    try:
        hook = Recorder()
        out = play_episode(env, RandomAgent(), AgentRequirements(cameras=()), spec_,
                           limits=EpisodeLimits(max_steps=5), hooks=[hook])
        assert out.termination == "time_limit" and out.steps == 5
        assert [c[0] for c in hook.calls] == ["start", "step", "step", "step", "step", "step", "end"]
        hook = Recorder()
        out = play_episode(env, FailsAtStep3(), AgentRequirements(cameras=()), spec_,
                           limits=EpisodeLimits(max_steps=5), hooks=[hook])
        assert out.termination == "agent_error" and out.steps == 2 and "boom" in out.error["message"]
        assert [c[0] for c in hook.calls] == ["start", "step", "step", "end"]
        row = run_episode(env, RandomAgent(), AgentRequirements(cameras=()), spec_, limits=EpisodeLimits(max_steps=4))
        assert (row["steps"], row["sim_time_s"], row["termination"]) == (4, 4 / spec.CONTROL_FREQ, "time_limit")
        env.reset(seed=spec_.seed, options=spec_.reset_options())
        assert row["start"] == env.unwrapped.physics_fingerprint()  # the state the episode started from
    finally:
        env.close()


def test_a_group_figure_is_as_weak_as_its_weakest_episode():
    assert _weakest(["counter", "estimated", "counter"]) == "estimated"
    assert _weakest(["counter", "integrated"]) == "integrated"
    assert _weakest(["counter"]) == "counter"
