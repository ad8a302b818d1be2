"""Collection presets: which episodes a dataset holds, drawn from one seed.

An :class:`EpisodeSpec` fixes everything about one demonstration (blocks, initial and
goal configurations, the environment reset seed), so a preset is a deterministic list
and a resumed collection continues exactly where it stopped.
"""

from __future__ import annotations

import random
from dataclasses import asdict, dataclass
from itertools import combinations

from hanoi_env.task import BLOCKS, Configuration, Move, sample_configuration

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
    subsets = list(combinations(PAPER_BLOCKS, n_blocks)) if n_blocks <= 4 else [tuple(range(1, n_blocks + 1))]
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
    subsets = list(combinations(PAPER_BLOCKS, n_blocks)) if n_blocks <= 4 else [tuple(range(1, n_blocks + 1))]
    for i in range(n):
        ids = tuple(rng.choice(subsets))
        initial = sample_configuration(ids, rng)
        move = rng.choice(list(initial.legal_moves()))
        goal = initial.apply(move)
        specs.append(EpisodeSpec(i, "stack", ids, initial.to_mapping(), goal.to_mapping(), rng.randrange(2**31)))
    return specs


LARGE_BLOCK_POOL = (1, 2, 3, 4, 5)
NSM_100_BASE = 50  # nsm-100 begins with exactly the nsm-50 list of the same seed
MAX_DRAWS = 200


def _large_block_move(subsets: list[tuple[int, ...]], rng: random.Random) -> tuple[Configuration, Move]:
    """A random configuration of one of ``subsets`` and, in equal shares, a move in it of
    block 4 or 5, a move onto block 4 or 5, or block 4 onto block 5 (configurations are
    drawn until one has such a move; any legal move where MAX_DRAWS show none, as with
    one or two blocks)."""
    kind = rng.randrange(3)
    if kind == 2:
        subsets = [s for s in subsets if {4, 5} <= set(s)] or subsets
    ids = rng.choice(subsets)
    wanted = {0: lambda m: m.block >= 4, 1: lambda m: (m.onto or 0) >= 4,
              2: lambda m: (m.block, m.onto) == (4, 5) or {4, 5} - set(ids)}[kind]
    for _ in range(MAX_DRAWS):
        initial = sample_configuration(ids, rng)
        moves = [m for m in initial.legal_moves() if wanted(m)]
        if moves:
            return initial, rng.choice(moves)
    return initial, rng.choice(list(initial.legal_moves()))


def _nsm_100(n: int, rng: random.Random, n_blocks: int) -> list[EpisodeSpec]:
    """nsm-50's demonstrations, then single moves of and onto the larger blocks, block 5 included.

    The first ``NSM_100_BASE`` episodes are nsm-50's (the same random draws). The rest draw
    ``n_blocks`` of blocks 1-5 with block 4 or 5 among them, so the purple block 5 is seen in
    3-block scenes (the 4- and 5-block settings never are), and move block 4 or 5, put a
    block onto one of them, or put block 4 onto block 5 (:func:`_large_block_move`):
    nsm-50's uniform choice of a legal move mostly moves blocks 1 and 2, and never puts a
    block onto block 4.
    """
    specs = _nsm_50(min(n, NSM_100_BASE), rng, n_blocks)
    subsets = [s for s in combinations(LARGE_BLOCK_POOL, n_blocks) if max(s) >= 4] or [tuple(range(1, n_blocks + 1))]
    for i in range(len(specs), n):
        initial, move = _large_block_move(subsets, rng)
        specs.append(EpisodeSpec(i, "stack", initial.blocks, initial.to_mapping(), initial.apply(move).to_mapping(),
                                 rng.randrange(2**31)))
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
    # nsm-50 plus 50 moves of the larger blocks (block 5 in 3-block scenes): see _nsm_100
    "nsm-100": {"episodes": 100, "build": _nsm_100, "node_transitions": True, "labels": True, "complete": True,
                "video": False, "random_arm_start": True},
}


def episode_specs(preset: str, episodes: int | None = None, seed: int = 0, n_blocks: int = 3) -> list[EpisodeSpec]:
    """The preset's episode list (``episodes`` overrides its size)."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
    if not 1 <= n_blocks <= len(BLOCKS):
        raise ValueError(f"n_blocks={n_blocks} must be from 1 to {len(BLOCKS)}")
    n = PRESETS[preset]["episodes"] if episodes is None else episodes
    if n < 1:
        raise ValueError(f"episodes={n} must be at least 1")
    return PRESETS[preset]["build"](n, random.Random(seed), n_blocks)
