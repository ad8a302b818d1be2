"""Training the sub-policies (diffusion) and their termination classifiers.

Per sub-step of :data:`~nsm_agent.skills.demonstrations.SUBSTEPS`:

- the policy learns ``horizon`` future actions from the last ``n_obs_steps`` feature
  frames, both taken inside the sub-step's segment of each demonstration (histories
  padded with the segment's first frame, action chunks with its last action, as in
  Diffusion Policy); perceived-position features get Gaussian noise of the size of the
  perception's error, drawn afresh for every batch;
- the termination classifier (scikit-learn gradient boosting) learns "this sub-step is
  over" from one frame of features: negatives are the segment's frames, positives the
  first frames of the next segment (the demonstrator switched there), or for the last
  sub-step the trailing frames where the arm stands still (the move is over).

Deterministic: torch and numpy generators from the seed, one intra-op thread count.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from nsm_agent.skills.demonstrations import SUBSTEPS, DemonstrationSet
from nsm_agent.skills.features import FEATURE_NAMES, POSITION_FEATURES

__all__ = ["SkillTrainingConfig", "policy_samples", "termination_samples", "train_policy", "train_termination"]

STILL = 1e-3  # |translation command| below which the demonstrator's arm stands still


@dataclass(frozen=True)
class SkillTrainingConfig:
    """Hyperparameters of skill training (defaults: what the shipped model used)."""

    iterations: int = 3000
    batch_size: int = 256
    learning_rate: float = 1e-3
    weight_decay: float = 1e-6
    position_noise_m: float = 0.0015
    termination_positives: int = 3
    termination_noise_copies: int = 3
    # the clean chunk is predicted ("sample"): on these near-deterministic demonstrations it
    # reached a third of the epsilon model's action error in the same 800 iterations
    diffusion: dict[str, Any] = field(default_factory=lambda: {"backbone": "mlp", "width": 128, "layers": 3,
                                                              "prediction": "sample"})
    threads: int = 2

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def policy_samples(demos: DemonstrationSet, substep: str, n_obs_steps: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Observation histories (N, n_obs_steps, F) and action chunks (N, horizon, 7) of one sub-step."""
    obs, acts = [], []
    for d in demos.demonstrations:
        s, e = d.segments[substep]
        for t in range(s, e):
            hist = [max(s, t - k) for k in range(n_obs_steps - 1, -1, -1)]
            fut = [min(e - 1, t + k) for k in range(horizon)]
            obs.append(d.features[hist])
            acts.append(d.actions[fut])
    if not obs:
        raise ValueError(f"no demonstration frames for sub-step {substep!r}")
    return np.array(obs), np.array(acts)


def termination_samples(demos: DemonstrationSet, substep: str, positives: int) -> tuple[np.ndarray, np.ndarray]:
    """One-frame features and labels (1 = the sub-step is over) for a termination classifier."""
    X, y = [], []
    last = substep == SUBSTEPS[-1]
    for d in demos.demonstrations:
        s, e = d.segments[substep]
        if last:
            still = np.max(np.abs(d.actions[s:e, :3]), axis=1) < STILL
            k = e
            while k > s and still[k - 1 - s]:
                k -= 1
            neg, pos = range(s, k), range(k, e)
        else:
            nxt = SUBSTEPS[SUBSTEPS.index(substep) + 1]
            ns, ne = d.segments[nxt]
            neg, pos = range(s, e), range(ns, min(ne, ns + positives))
        X.extend(d.features[t] for t in neg)
        y.extend([0] * len(neg))
        X.extend(d.features[t] for t in pos)
        y.extend([1] * len(pos))
    X_arr, y_arr = np.array(X), np.array(y)
    if y_arr.sum() == 0 or y_arr.sum() == len(y_arr):
        raise ValueError(f"termination data of {substep!r} has a single class ({len(y_arr)} frames)")
    return X_arr, y_arr


def _noise(shape: tuple[int, ...], sigma: float, rng: np.random.Generator) -> np.ndarray:
    z = np.zeros(shape)
    z[..., list(POSITION_FEATURES)] = rng.normal(0.0, sigma, (*shape[:-1], len(POSITION_FEATURES)))
    return z


def train_termination(X: np.ndarray, y: np.ndarray, config: SkillTrainingConfig, seed: int):
    """A gradient-boosted classifier on noisy copies of the frames."""
    from sklearn.ensemble import HistGradientBoostingClassifier

    rng = np.random.default_rng(seed)
    copies = [X] + [X + _noise(X.shape, config.position_noise_m, rng) for _ in range(config.termination_noise_copies)]
    Xa, ya = np.concatenate(copies), np.tile(y, len(copies))
    clf = HistGradientBoostingClassifier(max_iter=200, learning_rate=0.1, random_state=seed)
    return clf.fit(Xa, ya)


def train_policy(obs: np.ndarray, actions: np.ndarray, config: SkillTrainingConfig, seed: int,
                 progress: Callable[[int, float], None] | None = None):
    """A :class:`~nsm_agent.skills.diffusion.DiffusionPolicy` trained by DDPM; returns (policy, losses)."""
    import torch

    from nsm_agent.skills.diffusion import DiffusionConfig, DiffusionPolicy

    torch.manual_seed(seed)
    torch.set_num_threads(config.threads)
    cfg = DiffusionConfig(obs_dim=len(FEATURE_NAMES), action_dim=actions.shape[-1],
                          n_obs_steps=obs.shape[1], horizon=actions.shape[1], **config.diffusion)
    policy = DiffusionPolicy(cfg)
    policy.fit_normalisation(obs.reshape(-1, obs.shape[-1]), actions.reshape(-1, actions.shape[-1]))
    opt = torch.optim.AdamW(policy.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, config.iterations)
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(seed)
    obs_t = torch.as_tensor(obs, dtype=torch.float32)
    act_t = torch.as_tensor(actions, dtype=torch.float32)
    losses = []
    policy.train()
    for it in range(config.iterations):
        idx = torch.as_tensor(rng.integers(0, len(obs), config.batch_size))
        o = obs_t[idx] + torch.as_tensor(_noise((config.batch_size, *obs.shape[1:]), config.position_noise_m, rng),
                                         dtype=torch.float32)
        loss = policy.loss(o, act_t[idx], generator=gen)
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        losses.append(float(loss.detach()))
        if progress is not None:
            progress(it, losses[-1])
    policy.eval()
    return policy, losses
