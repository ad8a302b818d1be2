"""Init-state files: written from the seeded resets, replayed exactly, checked against the run."""

import json

import gymnasium as gym
import numpy as np
import pytest

import hanoi_env  # noqa: F401  (registers the env)
from hanoi_env.benchmark.cli import main
from hanoi_env.benchmark.errors import UsageError
from hanoi_env.benchmark.init_states import (
    apply_init_states,
    read_init_states,
    shipped_init_states,
    write_init_states,
)
from hanoi_env.benchmark.results import read_results
from hanoi_env.benchmark.settings import SETTINGS, STARTS, episode_specs


def _steps(env, options, seed, n=25):
    """The reset's observation and ``n`` steps' of seeded random actions."""
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=seed, options=options)
    out = [obs]
    for _ in range(n):
        out.append(env.step(rng.uniform(-1, 1, 7).astype(np.float32))[0])
    return out


def _same(a, b) -> bool:
    return all(np.array_equal(x[k], y[k]) for x, y in zip(a, b, strict=True) for k in x)


def test_a_replayed_state_equals_the_seeded_reset(tmp_path):
    path = write_init_states(tmp_path / "hanoi3.npz", "hanoi3", "random", episodes=2, seed_set="test", progress=False)
    init = read_init_states(path)
    assert [s.seed for s in init.specs] == [1_000_000, 1_000_001]
    spec = init.specs[1]
    make = lambda: gym.make("HanoiRobosuite-v0", n_blocks=3, obs_mode="rgb+state", camera_size=32,  # noqa: E731
                            illegal_move="allow")
    seeded, replayed = make(), make()
    try:
        plain = {"initial": spec.initial, "goal": spec.goal}
        expected = _steps(seeded, plain, spec.seed)
        # another reset seed: another arm start and block noise, replaced by the file's state
        got = _steps(replayed, spec.reset_options(), spec.seed + 12345)
        assert _same(expected, got)
        assert not _same(expected, _steps(replayed, plain, spec.seed + 12345))  # without the state: another start
    finally:
        seeded.close()
        replayed.close()


@pytest.mark.parametrize("setting", sorted(n for n, s in SETTINGS.items() if not s.perturbation))
@pytest.mark.parametrize("start", STARTS)
def test_shipped_files_hold_this_codes_test_episodes(setting, start):
    init = read_init_states(shipped_init_states(setting, start))
    assert init.header["protocol"] == "paper" and init.header["seed_set"] == "test" and len(init.specs) == 50
    specs = episode_specs(setting, start, 50, 0, "paper", "test")
    assert [(s.seed, s.initial, s.goal) for s in init.specs] == [(s.seed, s.initial, s.goal) for s in specs]


def test_a_shipped_state_equals_the_seeded_reset_of_this_code():
    init = read_init_states(shipped_init_states("hanoi4", "random"))
    spec = init.specs[7]
    env = gym.make("HanoiRobosuite-v0", n_blocks=4, obs_mode="state", illegal_move="allow")
    try:
        env.reset(seed=spec.seed, options={"initial": spec.initial, "goal": spec.goal})
        now = env.unwrapped.init_state()
        assert set(now) == set(spec.init_state)
        assert all(np.array_equal(now[k], spec.init_state[k]) for k in now)
    finally:
        env.close()


def test_run_with_shipped_init_states_records_the_file(tmp_path):
    out = tmp_path / "r"
    assert main(["run", "--agent", "random", "--setting", "move", "--episodes", "2", "--seed-set", "test",
                 "--init-states", "shipped", "--out", str(out), "--no-progress-limit", "5", "--no-bars",
                 "--no-energy", "--camera-size", "32"]) == 0
    (path,) = out.glob("*.jsonl")
    header = read_results(path).header
    assert header["init_states"]["file"] == "move_test.npz" and len(header["init_states"]["sha256"]) == 16


def test_a_file_of_another_run_is_refused(tmp_path):
    init = read_init_states(shipped_init_states("hanoi3"))
    with pytest.raises(UsageError, match="holds setting 'hanoi3', this run 'hanoi4'"):
        apply_init_states(episode_specs("hanoi4", "tower", 2, 0, "paper", "test"), init, "hanoi4", "tower",
                          "paper", "test")
    with pytest.raises(UsageError, match="has no episode of seed 1000050"):
        apply_init_states(episode_specs("hanoi3", "tower", 51, 0, "paper", "test"), init, "hanoi3", "tower",
                          "paper", "test")
    with pytest.raises(UsageError, match="holds seed_set 'test', this run 'dev'"):
        apply_init_states(episode_specs("hanoi3", "tower", 2), init, "hanoi3", "tower", "paper", "dev")


def test_a_file_that_is_not_one_is_a_usage_error(tmp_path):
    bad = tmp_path / "x.npz"
    bad.write_text(json.dumps({"format": "nope"}))
    with pytest.raises(UsageError, match="is not an init-state file"):
        read_init_states(bad)


def test_a_bad_init_state_is_named():
    env = gym.make("HanoiRobosuite-v0", n_blocks=1, obs_mode="state")
    try:
        with pytest.raises(ValueError, match="has 383 values"):
            env.reset(seed=0, options={"init_state": {"mujoco": np.zeros(3)}})
        with pytest.raises(ValueError, match="an initial state is a mapping"):
            env.reset(seed=0, options={"init_state": [0.0] * 383})
    finally:
        env.close()
