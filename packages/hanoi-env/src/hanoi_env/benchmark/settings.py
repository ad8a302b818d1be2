"""Benchmark settings and the fixed episode list of each.

A setting is a task family; a start mode (``tower`` or ``random``) says where episodes
begin; an evaluation protocol (:mod:`hanoi_env.benchmark.protocols`) says which blocks
they use. :func:`episode_specs` turns (setting, start, N, base seed, protocol) into N
:class:`EpisodeSpec` — each an explicit initial and goal configuration plus the seed
passed to ``env.reset`` (which draws the block position noise) — so every agent run with
the same arguments sees exactly the same initial states, in any process. The specs are
computed here, in pure Python, and recorded in every results row.

| setting | blocks | episode |
|---|---|---|
| ``move`` | 3 | one pick-and-place of the optimal 3-block solution (the paper's Individual Move); tower start: move ``i mod 7`` of the standard game over the episode's blocks (so N=50 covers all seven about equally); random start: the first optimal move from a random valid configuration toward the right-hand tower |
| ``hanoi3`` | 3 | a full game to the tower on the right area |
| ``hanoi4`` | 4 | the same with 4 blocks (not in the paper's training data) |
| ``hanoi5`` | 5 | the same with 5 blocks (ours; the paper stops at 4) |
| ``hanoi6`` | 6 | the same with 6 blocks (63 optimal moves) |
| ``hanoi7`` | 7 | the same with 7 blocks (127 optimal moves) |
| ``hanoi3-<kind>``, ``hanoi4-<kind>`` | 3, 4 | ``hanoi3``'s / ``hanoi4``'s episodes (same seeds, starts, blocks) under one perturbation of :mod:`hanoi_env.perturbations` at magnitude 1: ``camera``, ``light``, ``texture``, ``shade``, ``distractors``, ``action-noise``, ``obs-noise``, ``push``, ``knock`` |

The ``paper`` protocol caps an episode at 7050 steps up to 4 blocks and in proportion to the
optimal moves beyond (:mod:`hanoi_env.benchmark.protocols`).

Blocks: under the ``paper`` protocol (the default) the 3-block settings use a random 3
of blocks 1-4, drawn from the episode seed; under ``strict`` blocks 1-3. ``hanoi4`` uses
blocks 1-4, ``hanoiN`` (N >= 4) blocks 1-N under both.

Seeds: episode ``i`` uses ``offset + base_seed + i``, the offset being its *seed set*'s
(:data:`SEED_SETS`): ``dev`` (the default, offset 0) holds the seeds everything is
developed and tuned on; ``test`` (offset 1,000,000) is a reserved block nobody tunes on,
for figures that must hold on unseen episodes. ``dev`` seeds stay below 1,000,000
(:func:`episode_specs` refuses a ``dev`` list that would reach into the test block).
Everything else an episode draws (the block subset, a random start) comes from its seed,
so a ``test`` episode differs from every ``dev`` one. Random starts draw the configuration
from ``random.Random(f"{setting}:{seed}")``, never the goal itself.
"""  # noqa: E501

from __future__ import annotations

import random
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from hanoi_env.benchmark.errors import UnknownSettingError, UsageError
from hanoi_env.benchmark.protocols import DEFAULT_PROTOCOL, Protocol, get_protocol
from hanoi_env.perturbations import KINDS as PERTURBATION_KINDS
from hanoi_env.task import Configuration, optimal_distance, sample_configuration, solve, solve_tower

__all__ = ["DEFAULT_SEED_SET", "SEED_SETS", "SETTINGS", "SETTING_GROUPS", "STANDARD_SETTINGS", "STARTS", "EpisodeSpec",
           "Setting", "check_seed_set", "episode_spec", "episode_specs", "get_setting", "setting_key"]

STARTS = ("tower", "random")
SEED_SETS: dict[str, int] = {"dev": 0, "test": 1_000_000}  # seed set -> offset of its episode seeds
DEFAULT_SEED_SET = "dev"


@dataclass(frozen=True)
class Setting:
    """A task family of the benchmark."""

    name: str
    n_blocks: int
    task: str  # the env's ``task`` ("hanoi" or "move")
    title: str  # as in the paper's tables
    # the env's ``perturbation`` (kind -> magnitude, hanoi_env.perturbations); () unperturbed
    perturbation: tuple[tuple[str, float], ...] = ()
    base: str | None = None  # the unperturbed setting whose episodes this one plays

    @property
    def episodes_of(self) -> str:
        """The setting whose episode list this one plays (itself, or its unperturbed base)."""
        return self.base or self.name

    @property
    def block_ids(self) -> tuple[int, ...]:
        """Blocks 1..n (the ``strict`` protocol's; see :meth:`Protocol.block_ids` for ``paper``)."""
        return tuple(range(1, self.n_blocks + 1))

    def to_dict(self) -> dict[str, Any]:
        out = {"name": self.name, "n_blocks": self.n_blocks, "task": self.task, "title": self.title}
        if self.perturbation:
            out.update(perturbation=dict(self.perturbation), base=self.base)
        return out


_UNPERTURBED = (
    Setting("move", 3, "move", "Individual Move"),
    Setting("hanoi3", 3, "hanoi", "3-Block Hanoi"),
    Setting("hanoi4", 4, "hanoi", "4-Block Hanoi"),
    Setting("hanoi5", 5, "hanoi", "5-Block Hanoi"),
    Setting("hanoi6", 6, "hanoi", "6-Block Hanoi"),
    Setting("hanoi7", 7, "hanoi", "7-Block Hanoi"),
)
#: the robustness settings' bases: each perturbation kind at magnitude 1 on these games
PERTURBED_BASES = ("hanoi3", "hanoi4")


def _perturbed(base: Setting, kind: str) -> Setting:
    tag = kind.replace("_", "-")
    return Setting(f"{base.name}-{tag}", base.n_blocks, base.task, f"{base.title}, {tag}", ((kind, 1.0),), base.name)


SETTINGS: dict[str, Setting] = {
    s.name: s
    for s in (*_UNPERTURBED, *(_perturbed(b, k) for b in _UNPERTURBED if b.name in PERTURBED_BASES
                               for k in PERTURBATION_KINDS))
}

#: ``--setting standard`` and ``make reproduce``'s settings: the paper's and 5 blocks;
#: ``large``: 6 and 7 blocks (hours per episode for a learned agent on a CPU); ``robustness``:
#: the perturbed games; ``all``: every setting.
STANDARD_SETTINGS: tuple[str, ...] = ("move", "hanoi3", "hanoi4", "hanoi5")
SETTING_GROUPS: dict[str, tuple[str, ...]] = {
    "standard": STANDARD_SETTINGS,
    "large": ("hanoi6", "hanoi7"),
    "robustness": tuple(name for name, s in SETTINGS.items() if s.perturbation),
    "all": tuple(SETTINGS),
}


def get_setting(name: str) -> Setting:
    """The setting called ``name`` (raises :class:`UnknownSettingError` listing the valid ones)."""
    try:
        return SETTINGS[name]
    except KeyError:
        raise UnknownSettingError(
            f"unknown setting {name!r}; choose from {', '.join(SETTINGS)} (or a group: {', '.join(SETTING_GROUPS)})"
        ) from None


def check_start(start: str) -> str:
    if start not in STARTS:
        raise UnknownSettingError(f"unknown start {start!r}; choose 'tower' or 'random'")
    return start


def check_seed_set(seed_set: str) -> str:
    """``seed_set`` if it is one of :data:`SEED_SETS`, else :class:`UsageError` naming them."""
    if not isinstance(seed_set, str) or seed_set not in SEED_SETS:
        raise UsageError(f"unknown seed set {seed_set!r}; choose from {', '.join(SEED_SETS)} (dev: the "
                         f"development seeds, test: the reserved block from {SEED_SETS['test']:,})")
    return seed_set


def setting_key(name: str, start: str) -> str:
    """``hanoi3`` for tower starts, ``hanoi3-random`` for random ones (file names, report rows)."""
    return name if start == "tower" else f"{name}-{start}"


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode: index, reset seed, initial and goal configuration (area -> ids, bottom to top)."""

    index: int
    seed: int
    initial: Mapping[str, list[int]]
    goal: Mapping[str, list[int]]
    # the settled simulation state to restore after the reset (an init-state file's:
    # hanoi_env.benchmark.init_states); None: the seeded reset's own
    init_state: Mapping[str, Any] | None = field(default=None, compare=False, repr=False)

    @property
    def blocks(self) -> tuple[int, ...]:
        """The episode's block ids, ascending."""
        return Configuration.from_mapping(self.initial).blocks

    def reset_options(self) -> dict[str, Any]:
        options = {"initial": {a: list(s) for a, s in self.initial.items()},
                   "goal": {a: list(s) for a, s in self.goal.items()}}
        if self.init_state is not None:
            options["init_state"] = self.init_state
        return options

    @property
    def optimal_moves(self) -> int:
        return optimal_distance(Configuration.from_mapping(self.initial), Configuration.from_mapping(self.goal))

    def first_command(self) -> str | None:
        """The first sub-task command of the optimal plan (what a planner-guided agent gets first)."""
        plan = solve(Configuration.from_mapping(self.initial), Configuration.from_mapping(self.goal))
        return plan[0].pick_command() if plan else None

    def to_dict(self) -> dict[str, Any]:
        return {"index": self.index, "seed": self.seed, "initial": dict(self.initial), "goal": dict(self.goal)}

    def to_job(self) -> dict[str, Any]:
        """:meth:`to_dict` with the ``init_state``: what a worker process is sent."""
        return {**self.to_dict(), "init_state": self.init_state}

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> EpisodeSpec:
        return cls(int(doc["index"]), int(doc["seed"]), dict(doc["initial"]), dict(doc["goal"]),
                   doc.get("init_state"))


def _spec(setting: Setting, start: str, index: int, seed: int, protocol: Protocol) -> EpisodeSpec:
    ids = protocol.block_ids(setting.n_blocks, seed)
    tower_goal = Configuration.tower(ids, "right")
    if setting.task == "move":
        if start == "tower":
            plan = solve_tower(list(ids))
            config = Configuration.tower(ids, "left")
            for m in plan[: index % len(plan)]:
                config = config.apply(m)
            move = plan[index % len(plan)]
        else:
            config = sample_configuration(ids, random.Random(f"{setting.episodes_of}:{seed}"), exclude=[tower_goal])
            move = solve(config, tower_goal)[0]
        initial, goal = config, config.apply(move)
    else:
        goal = tower_goal
        if start == "tower":
            initial = Configuration.tower(ids, "left")
        else:
            initial = sample_configuration(ids, random.Random(f"{setting.episodes_of}:{seed}"), exclude=[goal])
    return EpisodeSpec(index, seed, initial.to_mapping(), goal.to_mapping())


def episode_specs(setting: str | Setting, start: str = "tower", episodes: int = 50, base_seed: int = 0,
                  protocol: str | Protocol = DEFAULT_PROTOCOL, seed_set: str = DEFAULT_SEED_SET) -> list[EpisodeSpec]:
    """The fixed episode list of a setting under ``protocol`` from ``seed_set`` (see the module docstring)."""
    s = setting if isinstance(setting, Setting) else get_setting(setting)
    p = get_protocol(protocol)
    check_start(start)
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise UsageError(f"episodes must be a positive integer, got {episodes!r}")
    if isinstance(base_seed, bool) or not isinstance(base_seed, int) or base_seed < 0:
        raise UsageError(f"seed must be an integer >= 0, got {base_seed!r}")
    offset = SEED_SETS[check_seed_set(seed_set)]
    reserved = SEED_SETS["test"]
    if seed_set == "dev" and base_seed + episodes > reserved:
        raise UsageError(f"dev seeds must stay below {reserved:,} (the reserved test seeds): --seed {base_seed} "
                         f"with {episodes} episodes reaches {base_seed + episodes - 1:,}; use --seed-set test "
                         "for the test block")
    return [_spec(s, start, i, offset + base_seed + i, p) for i in range(episodes)]


def episode_spec(setting: str | Setting, start: str, index: int, protocol: str | Protocol = DEFAULT_PROTOCOL,
                 seed_set: str = DEFAULT_SEED_SET) -> EpisodeSpec:
    """Episode ``index`` of ``episode_specs(setting, start, index + 1, 0, protocol, seed_set)``,
    without building the ones before it."""
    s = setting if isinstance(setting, Setting) else get_setting(setting)
    check_start(start)
    offset = SEED_SETS[check_seed_set(seed_set)]
    if isinstance(index, bool) or not isinstance(index, int) or index < 0 or \
            (seed_set == "dev" and index >= SEED_SETS["test"]):
        raise UsageError(f"episode index must be an integer from 0 (below {SEED_SETS['test']:,} for dev seeds), "
                         f"got {index!r}")
    return _spec(s, start, index, offset + index, get_protocol(protocol))
