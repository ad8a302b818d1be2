"""A diffusion policy for one action-step sub-policy (reach-pick, grasp, reach-place, release).

Diffusion Policy (Chi et al., RSS 2023) in the configuration the paper's research code used:
DDPM with 100 training steps and the ``squaredcos_cap_v2`` schedule, a few DDIM steps at
inference (7), an action horizon of 16 predicted from 4 observation steps, of which 8 are
executed. Two noise predictors: ``"transformer"`` (the research config: 4 layers, 4 heads,
256 dimensions over the noisy action tokens, conditioned on observation tokens and the
diffusion step) and ``"mlp"`` (residual MLP on the flattened noisy chunk, observation
history and step embedding), the default here: on low-dimensional features it reaches the
same loss about 7x faster on a 2-core CPU (per batch of 128: 0.77 s for a 4x256 transformer,
0.1 s for a 2x128 one, less for the MLP), which keeps the whole NSM training under 15 minutes
without a GPU. The schedulers are diffusers' (``DDPMScheduler`` for training,
``DDIMScheduler`` for sampling), not rewritten here. Observations and actions are normalised to [-1, 1] with
ranges fitted on the training data and stored with the weights.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

__all__ = ["DiffusionConfig", "DiffusionPolicy"]


@dataclass(frozen=True)
class DiffusionConfig:
    """Sizes and schedule of a :class:`DiffusionPolicy` (defaults: the paper's research config)."""

    obs_dim: int
    action_dim: int
    n_obs_steps: int = 4
    horizon: int = 16
    n_action_steps: int = 8
    train_steps: int = 100
    inference_steps: int = 7
    layers: int = 4
    heads: int = 4
    width: int = 256
    beta_schedule: str = "squaredcos_cap_v2"
    backbone: str = "transformer"
    prediction: str = "epsilon"  # what the network predicts: "epsilon" (the noise) or "sample" (the clean chunk)
    # Observation columns also fed at fine resolution, clip(x / fine_scale, -1, 1): min-max scaling
    # over tens of centimetres squeezes a reach's last millimetres (where the demonstrator's
    # commands are not saturated) into a few hundredths of the unit range; these copies fill it.
    fine_features: tuple[int, ...] = ()
    fine_scale: float = 0.03
    # Smallest span of an observation column's normalisation range (in its units: metres,
    # rotation-matrix entries): a column nearly constant in the demonstrations (the open aperture,
    # 80 mm within 1 mm) must not be stretched so far that a 1 mm change reads as an unseen state.
    min_obs_span: float = 0.1

    def __post_init__(self) -> None:
        object.__setattr__(self, "fine_features", tuple(int(i) for i in self.fine_features))
        bad = [i for i in self.fine_features if not 0 <= i < self.obs_dim]
        if bad:
            raise ValueError(f"fine_features {bad} are not observation columns 0..{self.obs_dim - 1}")
        if not self.min_obs_span >= 0:
            raise ValueError(f"min_obs_span must be >= 0, got {self.min_obs_span!r}")
        if not self.fine_scale > 0:
            raise ValueError(f"fine_scale must be > 0, got {self.fine_scale!r}")
        if self.backbone not in BACKBONES:
            raise ValueError(f"unknown backbone {self.backbone!r}; valid backbones are {list(BACKBONES)}")
        if self.prediction not in ("epsilon", "sample"):
            raise ValueError(f"unknown prediction {self.prediction!r}; valid: 'epsilon', 'sample'")
        if not 1 <= self.n_action_steps <= self.horizon:
            raise ValueError(f"n_action_steps must be in [1, horizon={self.horizon}], got {self.n_action_steps}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["fine_features"] = list(self.fine_features)
        return d

    @property
    def input_dim(self) -> int:
        """Width of one encoded observation frame (the columns plus their fine copies)."""
        return self.obs_dim + len(self.fine_features)


BACKBONES = ("transformer", "mlp")


class _StepEmbedding(nn.Module):
    def __init__(self, width: int):
        super().__init__()
        self.width = width
        self.mlp = nn.Sequential(nn.Linear(width, width), nn.SiLU(), nn.Linear(width, width))

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.width // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32, device=t.device) / half)
        args = t.float()[:, None] * freqs[None]
        return self.mlp(torch.cat([torch.sin(args), torch.cos(args)], dim=-1))


class NoisePredictor(nn.Module):
    """Transformer encoder over [step token, observation tokens, noisy action tokens]."""

    def __init__(self, cfg: DiffusionConfig):
        super().__init__()
        w = cfg.width
        self.cfg = cfg
        self.obs_in = nn.Linear(cfg.input_dim, w)
        self.act_in = nn.Linear(cfg.action_dim, w)
        self.step = _StepEmbedding(w)
        self.pos = nn.Parameter(torch.zeros(1, 1 + cfg.n_obs_steps + cfg.horizon, w))
        layer = nn.TransformerEncoderLayer(w, cfg.heads, 4 * w, dropout=0.0, batch_first=True, norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, cfg.layers, enable_nested_tensor=False)
        self.out = nn.Sequential(nn.LayerNorm(w), nn.Linear(w, cfg.action_dim))

    def forward(self, noisy_actions: torch.Tensor, t: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        tokens = torch.cat([self.step(t)[:, None], self.obs_in(obs), self.act_in(noisy_actions)], dim=1) + self.pos
        h = self.encoder(tokens)
        return self.out(h[:, -self.cfg.horizon:])


class MLPNoisePredictor(nn.Module):
    """Residual MLP over the flattened noisy action chunk, FiLM-conditioned on the observation
    history and the diffusion step (each block's features scaled and shifted by them, as the
    conditional U-Net of Diffusion Policy does)."""

    def __init__(self, cfg: DiffusionConfig):
        super().__init__()
        w = cfg.width
        self.cfg = cfg
        self.step = _StepEmbedding(w)
        self.cond = nn.Sequential(
            nn.Linear(cfg.n_obs_steps * cfg.input_dim + w, 2 * w), nn.SiLU(), nn.Linear(2 * w, 2 * w)
        )
        self.inp = nn.Linear(cfg.horizon * cfg.action_dim, w)
        self.blocks = nn.ModuleList(
            nn.Sequential(nn.LayerNorm(w), nn.Linear(w, 2 * w), nn.SiLU(), nn.Linear(2 * w, w))
            for _ in range(cfg.layers)
        )
        self.films = nn.ModuleList(nn.Linear(2 * w, 2 * w) for _ in range(cfg.layers))
        self.out = nn.Sequential(nn.LayerNorm(w), nn.Linear(w, cfg.horizon * cfg.action_dim))

    def forward(self, noisy_actions: torch.Tensor, t: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        b = noisy_actions.shape[0]
        c = nn.functional.silu(self.cond(torch.cat([obs.reshape(b, -1), self.step(t)], dim=-1)))
        h = self.inp(noisy_actions.reshape(b, -1))
        for block, film in zip(self.blocks, self.films, strict=True):
            scale, shift = film(c).chunk(2, dim=-1)
            h = h + block(h * (1 + scale) + shift)
        return self.out(h).reshape(b, self.cfg.horizon, self.cfg.action_dim)


class DiffusionPolicy(nn.Module):
    """Observation history (B, n_obs_steps, obs_dim) -> action sequence (B, horizon, action_dim)."""

    def __init__(self, cfg: DiffusionConfig):
        super().__init__()
        from diffusers import DDIMScheduler, DDPMScheduler

        self.cfg = cfg
        self.model = NoisePredictor(cfg) if cfg.backbone == "transformer" else MLPNoisePredictor(cfg)
        kw = {"num_train_timesteps": cfg.train_steps, "beta_schedule": cfg.beta_schedule, "clip_sample": True,
              "prediction_type": cfg.prediction}
        self.train_scheduler = DDPMScheduler(**kw)
        self.sample_scheduler = DDIMScheduler(**kw)
        self.register_buffer("obs_low", -torch.ones(cfg.obs_dim))
        self.register_buffer("obs_high", torch.ones(cfg.obs_dim))
        self.register_buffer("act_low", -torch.ones(cfg.action_dim))
        self.register_buffer("act_high", torch.ones(cfg.action_dim))

    # -- normalisation ------------------------------------------------------------------------
    def fit_normalisation(self, obs: np.ndarray, actions: np.ndarray) -> None:
        """Ranges of the training data (obs (N, obs_dim), actions (N, action_dim)); observation
        ranges are widened to at least :attr:`DiffusionConfig.min_obs_span`."""
        for low, high, x, span in ((self.obs_low, self.obs_high, obs, self.cfg.min_obs_span),
                                   (self.act_low, self.act_high, actions, 0.0)):
            lo, hi = np.min(x, axis=0).astype(np.float64), np.max(x, axis=0).astype(np.float64)
            constant = hi - lo < 1e-4  # e.g. a gripper command that never changes: map it to 0
            pad = np.where(constant, 1.0, np.maximum(0.02 * (hi - lo), (span - (hi - lo)) / 2))
            low.copy_(torch.as_tensor(lo - pad, dtype=torch.float32))
            high.copy_(torch.as_tensor(hi + pad, dtype=torch.float32))

    def _encode(self, obs: torch.Tensor) -> torch.Tensor:
        """Observations in unit range, plus the fine copies of :attr:`DiffusionConfig.fine_features`."""
        o = self._to_unit(obs, self.obs_low, self.obs_high)
        if not self.cfg.fine_features:
            return o
        fine = torch.clamp(obs[..., list(self.cfg.fine_features)] / self.cfg.fine_scale, -1.0, 1.0)
        return torch.cat([o, fine], dim=-1)

    @staticmethod
    def _to_unit(x, low, high):
        return 2 * (x - low) / (high - low) - 1

    @staticmethod
    def _from_unit(x, low, high):
        return (x + 1) / 2 * (high - low) + low

    # -- training -----------------------------------------------------------------------------
    def loss(self, obs: torch.Tensor, actions: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """DDPM noise-prediction loss for a batch (obs (B, n_obs, obs_dim), actions (B, horizon, action_dim))."""
        x0 = self._to_unit(actions, self.act_low, self.act_high)
        o = self._encode(obs)
        noise = torch.randn(x0.shape, generator=generator, device=x0.device)
        t = torch.randint(0, self.cfg.train_steps, (x0.shape[0],), generator=generator, device=x0.device)
        noisy = self.train_scheduler.add_noise(x0, noise, t)
        target = noise if self.cfg.prediction == "epsilon" else x0
        return nn.functional.mse_loss(self.model(noisy, t, o), target)

    # -- inference ----------------------------------------------------------------------------
    @torch.no_grad()
    def sample(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """Actions (B, horizon, action_dim) in the data's units, by DDIM with ``inference_steps`` steps."""
        o = self._encode(obs)
        x = torch.randn((obs.shape[0], self.cfg.horizon, self.cfg.action_dim), generator=generator, device=obs.device)
        sched = self.sample_scheduler
        sched.set_timesteps(self.cfg.inference_steps)
        for t in sched.timesteps:
            eps = self.model(x, t.expand(x.shape[0]), o)
            x = sched.step(eps, t, x, generator=generator).prev_sample
        return self._from_unit(x.clamp(-1, 1), self.act_low, self.act_high)
