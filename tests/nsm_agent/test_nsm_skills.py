"""nsm_agent.skills: a diffusion sub-policy learns on a tiny dataset and samples valid actions."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("diffusers")

from nsm_agent.skills import DiffusionConfig, DiffusionPolicy  # noqa: E402


def _reach_data(n: int, cfg: DiffusionConfig, seed: int):
    """Relative target positions (obs) -> displacements toward them (actions), like reach-pick."""
    rng = np.random.default_rng(seed)
    rel = rng.uniform(-0.1, 0.1, size=(n, 3))
    obs = np.repeat(rel[:, None, :], cfg.n_obs_steps, axis=1).astype(np.float32)
    step = np.clip(rel * 0.5, -0.02, 0.02)
    actions = np.repeat(np.c_[step, -np.ones(n)][:, None, :], cfg.horizon, axis=1).astype(np.float32)
    return torch.as_tensor(obs), torch.as_tensor(actions)


def test_a_sub_policy_lowers_its_loss_and_samples_actions_in_range():
    torch.manual_seed(0)
    cfg = DiffusionConfig(obs_dim=3, action_dim=4, layers=1, heads=2, width=32)
    policy = DiffusionPolicy(cfg)
    obs, actions = _reach_data(256, cfg, 0)
    policy.fit_normalisation(obs.reshape(-1, 3).numpy(), actions.reshape(-1, 4).numpy())
    opt = torch.optim.AdamW(policy.parameters(), lr=2e-3)
    g = torch.Generator().manual_seed(0)
    losses = []
    for _ in range(200):
        idx = torch.randint(0, len(obs), (64,), generator=g)
        loss = policy.loss(obs[idx], actions[idx], generator=g)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert np.mean(losses[-20:]) < 0.5 * np.mean(losses[:20])

    out = policy.sample(obs[:8], generator=torch.Generator().manual_seed(1))
    assert out.shape == (8, cfg.horizon, cfg.action_dim)
    # within the normalisation range fitted on the data (the data's range, 2 % margin) ...
    assert bool(((out >= policy.act_low) & (out <= policy.act_high)).all())
    low, high = actions.reshape(-1, 4).min(0).values[:3], actions.reshape(-1, 4).max(0).values[:3]
    assert bool(((out[..., :3] >= low - 0.05 * (high - low)) & (out[..., :3] <= high + 0.05 * (high - low))).all())
    # ... and it learned the gripper command "open" (-1) of every demonstration
    assert abs(float(out[..., 3].mean()) + 1.0) < 0.1


def test_sampling_is_deterministic_for_a_seed():
    torch.manual_seed(0)
    cfg = DiffusionConfig(obs_dim=3, action_dim=4, layers=1, heads=2, width=16)
    policy = DiffusionPolicy(cfg)
    obs, _ = _reach_data(4, cfg, 1)
    a = policy.sample(obs, generator=torch.Generator().manual_seed(3))
    b = policy.sample(obs, generator=torch.Generator().manual_seed(3))
    assert torch.equal(a, b)


def test_default_config_is_the_papers():
    cfg = DiffusionConfig(obs_dim=10, action_dim=4)
    assert ((cfg.train_steps, cfg.inference_steps, cfg.horizon, cfg.n_obs_steps, cfg.n_action_steps)
            == (100, 7, 16, 4, 8))
    assert (cfg.layers, cfg.heads, cfg.width, cfg.beta_schedule) == (4, 4, 256, "squaredcos_cap_v2")


def test_a_nearly_constant_observation_is_not_stretched_over_the_unit_range():
    """The open fingers' aperture varies by a millimetre in every reach-pick frame: normalised on
    that range alone, 1 mm less would read as far outside the data; the span floor keeps it near."""
    cfg = DiffusionConfig(obs_dim=2, action_dim=1, min_obs_span=0.1)
    policy = DiffusionPolicy(cfg)
    rng = np.random.default_rng(0)
    obs = np.c_[rng.uniform(-0.3, 0.3, 100), rng.uniform(0.0795, 0.0805, 100)]
    policy.fit_normalisation(obs, rng.uniform(-1, 1, (100, 1)))
    unit = policy._to_unit(torch.tensor([[0.0, 0.079]]), policy.obs_low, policy.obs_high)
    assert abs(float(unit[0, 1])) < 0.05  # 1 mm below the data: still near the middle
    # wide columns as before
    assert float(policy.obs_high[0] - policy.obs_low[0]) == pytest.approx(0.6 * 1.04, rel=0.02)
    without = DiffusionPolicy(DiffusionConfig(obs_dim=2, action_dim=1, min_obs_span=0.0))
    without.fit_normalisation(obs, rng.uniform(-1, 1, (100, 1)))
    # outside [-1, 1]
    assert float(without._to_unit(torch.tensor([[0.0, 0.079]]), without.obs_low, without.obs_high)[0, 1]) < -1.5
    with pytest.raises(ValueError, match="min_obs_span"):
        DiffusionConfig(obs_dim=2, action_dim=1, min_obs_span=-1.0)
