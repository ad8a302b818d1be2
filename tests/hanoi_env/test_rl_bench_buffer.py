"""bench/rl_rewards.py's demonstration-mixing replay buffer: each batch takes its share."""

from __future__ import annotations

import importlib.util
import pickle
import sys
from pathlib import Path

import numpy as np
import pytest
from gymnasium import spaces

pytest.importorskip("stable_baselines3")

BENCH = Path(__file__).resolve().parents[2] / "bench" / "rl_rewards.py"


def _bench():
    spec = importlib.util.spec_from_file_location("rl_rewards", BENCH)
    module = importlib.util.module_from_spec(spec)
    sys.modules["rl_rewards"] = module  # as a spawned run imports it: its buffer must pickle
    spec.loader.exec_module(module)
    return module


def _buffer(share: float, demos: int, online: int):
    cls = _bench().DemoMixReplayBuffer
    buf = cls(1_000, spaces.Box(-1, 1, (1,), np.float32), spaces.Box(-1, 1, (1,), np.float32), device="cpu",
              demo_share=share)
    for i in range(demos + online):
        if i == demos:
            buf.mark_demonstrations()
        # the observation tags each transition: 1 for a demonstration, 0 for the agent's own
        tag = np.array([[1.0 if i < demos else 0.0]], np.float32)
        buf.add(tag, tag, np.zeros((1, 1), np.float32), np.zeros(1), np.zeros(1), [{}])
    if online == 0:
        buf.mark_demonstrations()
    return buf


@pytest.mark.parametrize("share", [0.0, 0.25, 0.5, 1.0])
def test_each_batch_draws_its_share_from_the_demonstrations(share):
    np.random.seed(0)
    # 10 demonstrations against 490 own transitions: uniform sampling would give 2 % of a batch
    batch = _buffer(share, demos=10, online=490).sample(256)
    assert batch.observations.sum().item() == round(share * 256)


def test_before_any_own_transition_the_batch_is_all_demonstrations():
    np.random.seed(0)
    batch = _buffer(0.5, demos=10, online=0).sample(64)
    assert batch.observations.sum().item() == 64


def test_a_share_outside_zero_one_is_refused():
    with pytest.raises(ValueError, match="demo_share must be in"):
        _buffer(1.5, demos=0, online=0)


def test_the_buffer_survives_a_checkpoint():
    """SB3 pickles the replay buffer beside each checkpoint (save_replay_buffer)."""
    np.random.seed(0)
    buf = pickle.loads(pickle.dumps(_buffer(0.5, demos=10, online=90)))
    assert (buf.n_demos, buf.demo_share) == (10, 0.5)
    assert buf.sample(64).observations.sum().item() == 32


def test_no_share_samples_uniformly():
    np.random.seed(0)
    batch = _buffer(None, demos=250, online=250).sample(2_000)
    assert 850 < batch.observations.sum().item() < 1_150  # about half, as SB3 samples


def test_behaviour_cloning_moves_the_actor_towards_the_demonstrated_action():
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # a tiny MLP: more threads only wait on each other
    torch.manual_seed(0)
    np.random.seed(0)
    bench = _bench()
    model = SAC("MlpPolicy", gym.make("Pendulum-v1"), seed=0, device="cpu", learning_starts=0,
                replay_buffer_class=bench.DemoMixReplayBuffer, replay_buffer_kwargs={"demo_share": 0.5})
    rng = np.random.default_rng(0)
    for _ in range(300):  # demonstrations that always act 0.25 (the actor's [-1, 1] scale, as stored)
        obs = rng.uniform(-1, 1, (1, 3)).astype(np.float32)
        model.replay_buffer.add(obs, obs, np.array([[0.25]], np.float32), np.zeros(1), np.zeros(1), [{}])
    model.replay_buffer.mark_demonstrations()
    probe = torch.as_tensor(rng.uniform(-1, 1, (64, 3)).astype(np.float32))
    before = (model.actor(probe, deterministic=True) - 0.25).abs().mean().item()
    for _ in range(200):
        bench.behaviour_cloning_step(model, 1.0, batch_size=64, q_filter=False)
    after = (model.actor(probe, deterministic=True) - 0.25).abs().mean().item()
    torch.set_num_threads(threads)
    assert after < 0.05 < before


def _pendulum_sac_with_demos(bench, action: float = 0.25, n: int = 300):
    """A tiny SAC whose replay buffer starts with ``n`` demonstrations that always act ``action``."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import SAC

    torch.manual_seed(0)
    np.random.seed(0)
    model = SAC("MlpPolicy", gym.make("Pendulum-v1"), seed=0, device="cpu", learning_starts=0,
                replay_buffer_class=bench.DemoMixReplayBuffer, replay_buffer_kwargs={"demo_share": 0.5})
    rng = np.random.default_rng(0)
    for _ in range(n):
        obs = rng.uniform(-1, 1, (1, 3)).astype(np.float32)
        model.replay_buffer.add(obs, obs, np.array([[action]], np.float32), np.zeros(1), np.zeros(1), [{}])
    model.replay_buffer.mark_demonstrations()
    return model, torch.as_tensor(rng.uniform(-1, 1, (64, 3)).astype(np.float32))


def test_pretraining_fits_the_mean_and_narrows_the_spread():
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    bench = _bench()
    model, probe = _pendulum_sac_with_demos(bench)
    _, log_std_before, _ = model.actor.get_action_dist_params(probe)
    first = bench.behaviour_cloning_pretrain(model, 1, batch_size=64)
    last = bench.behaviour_cloning_pretrain(model, 300, batch_size=64)
    mean, log_std, _ = model.actor.get_action_dist_params(probe)
    torch.set_num_threads(threads)
    assert last < first
    assert (torch.tanh(mean) - 0.25).abs().mean().item() < 0.05
    assert log_std.mean().item() < log_std_before.mean().item() - 1.0  # a spread fitted, not SAC's initial one


def test_pretraining_takes_a_saturated_demonstrated_action():
    """The expert's gripper commands are +-1: the likelihood stays finite (the action is clipped)."""
    import torch

    bench = _bench()
    model, probe = _pendulum_sac_with_demos(bench, action=1.0)
    loss = bench.behaviour_cloning_pretrain(model, 50, batch_size=64)
    assert np.isfinite(loss)
    assert model.actor(probe, deterministic=True).mean().item() > 0.5
    assert all(torch.isfinite(p).all() for p in model.actor.parameters())


def test_a_q_scaled_cloning_step_is_scaled_by_the_critic():
    """With ``q_scaled`` the loss is the fixed one times mean |Q|: a critic scaled by 100 moves the
    actor more than the unscaled step does (one SGD step, the same batch)."""
    import torch

    bench = _bench()
    moves = []
    for q_scaled in (False, True):
        model, _ = _pendulum_sac_with_demos(bench)
        for q in model.critic.q_networks:  # a critic whose values are about 100
            torch.nn.init.constant_(q[-1].bias, 100.0)
        model.actor.optimizer = torch.optim.SGD(model.actor.parameters(), lr=1e-3)
        before = [p.detach().clone() for p in model.actor.parameters()]
        np.random.seed(1)
        bench.behaviour_cloning_step(model, 1.0, batch_size=64, q_filter=False, q_scaled=q_scaled)
        after = list(model.actor.parameters())
        moves.append(sum((a.detach() - b).abs().sum().item() for a, b in zip(after, before, strict=True)))
    assert moves[1] > 50 * moves[0]


def test_the_table_keeps_behaviour_cloning_apart():
    bench = _bench()
    rows = [{"timesteps": 0, "success_rate": 0.6, "mean_subtasks": 1.4, "bc_pretrain_steps": 5_000},
            {"timesteps": 5_000, "success_rate": 0.2, "mean_subtasks": 0.8},
            {"timesteps": 9_000, "success_rate": 0.4, "mean_subtasks": 1.2}]
    assert bench.table_row("dense+demos", rows) == "| dense+demos | 9,000 | 2 | 60% (5,000 steps) | 40% | 40% | 1.20 |"
    assert bench.table_row("sparse", rows[1:]) == "| sparse | 9,000 | 2 | - | 40% | 40% | 1.20 |"


@pytest.mark.parametrize(("value", "valid"), [("auto", True), ("auto_0.1", True), ("0.05", True),
                                              ("auto_0", False), ("-1", False), ("autox", False), ("", False)])
def test_entropy_coefficients_are_checked(value, valid):
    assert _bench()._valid_ent_coef(value) is valid
