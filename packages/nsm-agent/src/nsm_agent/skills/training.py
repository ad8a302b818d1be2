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
  sub-step the trailing frames where the arm stands still (the move is over). Copies of
  the positives with the sub-step's target object moved 3-40 cm sideways are negatives
  too: the demonstrations never show the hand low and far from its target, and without
  them a classifier fired on height and aperture alone, 40 cm from the block.

Each sub-step learns on its own columns (:data:`~nsm_agent.skills.features.SUBSTEP_FEATURES`).

Deterministic: torch and numpy generators from the seed, one intra-op thread count.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from nsm_agent.skills.demonstrations import SUBSTEPS, DemonstrationSet
from nsm_agent.skills.features import (
    FINE_FEATURES,
    POSITION_NAMES,
    SUBSTEP_FEATURES,
    SUBSTEP_TARGET,
    feature_columns,
    saturate_features,
)

__all__ = ["SkillTrainingConfig", "displaced_negatives", "policy_samples", "termination_samples", "train_policy",
           "train_termination"]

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
    # Positives (hand-over frames) are copied with this much position noise, wider than the
    # perception's: a learned policy arrives a few millimetres further off than the demonstrator
    # (4 mm tolerance), which the next sub-step copes with, so the classifier must fire there too.
    termination_positive_noise_m: float = 0.004
    termination_displaced_copies: int = 5
    termination_displacement_m: tuple[float, float] = (0.03, 0.40)
    # The clean chunk is predicted ("sample"): on these near-deterministic demonstrations it reaches
    # a third of the epsilon model's action error in as many iterations.
    # One observation frame, not the research config's 4: the demonstrator is a function of the
    # current features, and a history lets a policy copy the arm's recent motion instead of
    # reading the state (the "copycat" problem of behaviour cloning, Wen et al., NeurIPS 2020).
    diffusion: dict[str, Any] = field(default_factory=lambda: {"backbone": "mlp", "width": 128, "layers": 3,
                                                              "prediction": "sample", "n_obs_steps": 1})
    # one intra-op thread: beside another process on 2 cores, two threads spin on each other
    # (4-6 iterations per second against about 75 for one)
    threads: int = 1
    # also learn from every demonstration mirrored across y = 0 (demonstrations.mirrored)
    mirror: bool = True

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["termination_displacement_m"] = list(self.termination_displacement_m)
        return d


def policy_samples(
    demos: DemonstrationSet, substep: str, n_obs_steps: int, horizon: int
) -> tuple[np.ndarray, np.ndarray]:
    """Observation histories (N, n_obs_steps, F) and action chunks (N, horizon, 7) of one sub-step
    (F: the sub-step's columns, :func:`~nsm_agent.skills.features.feature_columns`)."""
    cols = feature_columns(substep)
    obs, acts = [], []
    for d in demos.demonstrations:
        s, e = d.segments[substep]
        for t in range(s, e):
            hist = [max(s, t - k) for k in range(n_obs_steps - 1, -1, -1)]
            fut = [min(e - 1, t + k) for k in range(horizon)]
            obs.append(d.features[hist][:, cols])
            acts.append(d.actions[fut])
    if not obs:
        raise ValueError(f"no demonstration frames for sub-step {substep!r}")
    return np.array(obs), np.array(acts)


def termination_samples(demos: DemonstrationSet, substep: str, positives: int) -> tuple[np.ndarray, np.ndarray]:
    """One-frame features (the sub-step's columns) and labels (1 = the sub-step is over)."""
    cols = feature_columns(substep)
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
        X.extend(d.features[t, cols] for t in neg)
        y.extend([0] * len(neg))
        X.extend(d.features[t, cols] for t in pos)
        y.extend([1] * len(pos))
    X_arr, y_arr = np.array(X), np.array(y)
    if y_arr.sum() == 0 or y_arr.sum() == len(y_arr):
        raise ValueError(f"termination data of {substep!r} has a single class ({len(y_arr)} frames)")
    return X_arr, y_arr


def _noise(shape: tuple[int, ...], sigma: float, rng: np.random.Generator, names: tuple[str, ...]) -> np.ndarray:
    """Gaussian noise on the position columns of frames whose columns are ``names``."""
    idx = [i for i, n in enumerate(names) if n in POSITION_NAMES]
    z = np.zeros(shape)
    z[..., idx] = rng.normal(0.0, sigma, (*shape[:-1], len(idx)))
    return z


def displaced_negatives(X_pos: np.ndarray, substep: str, config: SkillTrainingConfig,
                        rng: np.random.Generator) -> np.ndarray:
    """Copies of hand-over frames with the sub-step's target object moved sideways (not over)."""
    names = SUBSTEP_FEATURES[substep]
    target = SUBSTEP_TARGET[substep]
    ix, iy = names.index(f"{target}_dx"), names.index(f"{target}_dy")
    out = np.repeat(X_pos, config.termination_displaced_copies, axis=0)
    low, high = config.termination_displacement_m
    r = rng.uniform(low, high, len(out))
    a = rng.uniform(0.0, 2 * np.pi, len(out))
    out[:, ix] += r * np.cos(a)
    out[:, iy] += r * np.sin(a)
    return saturate_features(out, names)  # as the agent computes them


def train_termination(X: np.ndarray, y: np.ndarray, config: SkillTrainingConfig, seed: int, *, substep: str):
    """A gradient-boosted classifier on noisy copies of the frames (positives noised wider) and
    displaced copies of the positives (negatives); ``X`` has ``substep``'s columns."""
    from sklearn.ensemble import HistGradientBoostingClassifier

    names = SUBSTEP_FEATURES[substep]
    if X.shape[1] != len(names):
        raise ValueError(f"termination frames have {X.shape[1]} columns, {substep} sees {len(names)}")
    rng = np.random.default_rng(seed)
    sigma = np.where(y[:, None] == 1, config.termination_positive_noise_m, config.position_noise_m)
    copies = [X] + [X + sigma * _noise(X.shape, 1.0, rng, names) for _ in range(config.termination_noise_copies)]
    labels = [y] * len(copies)
    if config.termination_displaced_copies:
        far = displaced_negatives(X[y == 1], substep, config, rng)
        copies.append(far)
        labels.append(np.zeros(len(far), dtype=y.dtype))
    Xa, ya = np.concatenate(copies), np.concatenate(labels)
    clf = HistGradientBoostingClassifier(max_iter=200, learning_rate=0.1, random_state=seed)
    return clf.fit(Xa, ya)


def train_policy(obs: np.ndarray, actions: np.ndarray, config: SkillTrainingConfig, seed: int,
                 progress: Callable[[int, float], None] | None = None, *, substep: str):
    """A :class:`~nsm_agent.skills.diffusion.DiffusionPolicy` trained by DDPM on ``substep``'s
    columns (``obs`` (N, n_obs_steps, F)); returns (policy, losses)."""
    import torch

    from nsm_agent.skills.diffusion import DiffusionConfig, DiffusionPolicy

    torch.manual_seed(seed)
    torch.set_num_threads(config.threads)
    names = SUBSTEP_FEATURES[substep]
    if obs.shape[-1] != len(names):
        raise ValueError(f"observations have {obs.shape[-1]} columns, {substep} sees {len(names)}")
    fine = [names.index(n) for n in FINE_FEATURES if n in names]
    # the samples' shapes carry the history and horizon (policy_samples took them from config.diffusion)
    params = {"fine_features": fine, **config.diffusion, "n_obs_steps": obs.shape[1], "horizon": actions.shape[1]}
    cfg = DiffusionConfig(obs_dim=len(names), action_dim=actions.shape[-1], **params)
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
        o = obs_t[idx] + torch.as_tensor(
            _noise((config.batch_size, *obs.shape[1:]), config.position_noise_m, rng, names), dtype=torch.float32)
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
