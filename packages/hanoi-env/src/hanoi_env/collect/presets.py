"""Collection presets: which episodes a dataset holds, drawn from one seed.

An :class:`EpisodeSpec` fixes everything about one demonstration (blocks, initial and
goal configurations, the environment reset seed), so a preset is a deterministic list
and a resumed collection continues exactly where it stopped.
"""

from __future__ import annotations

import random
from dataclasses import asdict, dataclass
from itertools import combinations

from hanoi_env.task import Configuration, sample_configuration

__all__ = ["PRESETS", "EpisodeSpec", "episode_specs"]

PAPER_BLOCKS = (1, 2, 3, 4)


@dataclass(frozen=True)
class EpisodeSpec:
    """One demonstration to collect."""

    index: int
    kind: str  # "hanoi" (full game) or "stack" (one pick + one place)
    block_ids: tuple[int, ...]
    initial: dict
    goal: dict
    reset_seed: int

    def to_dict(self) -> dict:
        d = asdict(self)
        d["block_ids"] = list(self.block_ids)
        return d


def _vla_300(n: int, rng: random.Random, n_blocks: int) -> list[EpisodeSpec]:
    """Half full games from the standard tower, half from random valid configurations."""
    specs = []
    subsets = list(combinations(PAPER_BLOCKS, n_blocks)) if n_blocks <= 4 else [tuple(range(1, 6))]
    for i in range(n):
        ids = tuple(rng.choice(subsets))
        goal = Configuration.tower(ids, "right")
        if i < (n + 1) // 2:
            initial = Configuration.tower(ids, "left")
        else:
            initial = sample_configuration(ids, rng, exclude=[goal])
        specs.append(EpisodeSpec(i, "hanoi", ids, initial.to_mapping(), goal.to_mapping(), rng.randrange(2**31)))
    return specs


def _nsm_50(n: int, rng: random.Random, n_blocks: int) -> list[EpisodeSpec]:
    """Random legal single moves (Stacking tasks) from random configurations."""
    specs = []
    subsets = list(combinations(PAPER_BLOCKS, n_blocks)) if n_blocks <= 4 else [tuple(range(1, 6))]
    for i in range(n):
        ids = tuple(rng.choice(subsets))
        initial = sample_configuration(ids, rng)
        move = rng.choice(list(initial.legal_moves()))
        goal = initial.apply(move)
        specs.append(EpisodeSpec(i, "stack", ids, initial.to_mapping(), goal.to_mapping(), rng.randrange(2**31)))
    return specs


PRESETS = {
    "vla-300": {"episodes": 300, "build": _vla_300, "node_transitions": False, "labels": False, "complete": False,
                "video": True, "random_arm_start": False},
    # per-frame ground-truth block poses as training labels for the NSM's perception;
    # "complete": each demonstration runs to the end of the expert's release and retract;
    # "video": False: lossless PNG frames, because perception trained on AV1 frames (crf 30,
    # yuv420) misplaces blocks seen in raw renders by up to 17 mm (blob features shift)
    # "random_arm_start": each demonstration starts from a seeded arm position over the areas
    "nsm-50": {"episodes": 50, "build": _nsm_50, "node_transitions": True, "labels": True, "complete": True,
               "video": False, "random_arm_start": True},
}


def episode_specs(preset: str, episodes: int | None = None, seed: int = 0, n_blocks: int = 3) -> list[EpisodeSpec]:
    """The preset's episode list (``episodes`` overrides its size)."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
    if not 1 <= n_blocks <= 5:
        raise ValueError(f"n_blocks={n_blocks} must be from 1 to 5")
    n = PRESETS[preset]["episodes"] if episodes is None else episodes
    if n < 1:
        raise ValueError(f"episodes={n} must be at least 1")
    return PRESETS[preset]["build"](n, random.Random(seed), n_blocks)
