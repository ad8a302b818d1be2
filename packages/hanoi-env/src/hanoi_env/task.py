"""The symbolic Towers-of-Hanoi task: blocks, areas, configurations, moves and solvers.

Pure Python, no simulator import. A :class:`Configuration` is one stack per area, bottom
to top; it is *valid* when no block rests on a smaller one. Because every block has a
distinct size, a valid configuration is fully described by the area each block is in,
which is how the solvers enumerate states (``3 ** n`` of them).

Example::

    >>> from hanoi_env.task import Configuration, solve
    >>> start = Configuration.tower([1, 2, 3], "left")
    >>> goal = Configuration.tower([1, 2, 3], "right")
    >>> len(solve(start, goal))
    7
"""

from __future__ import annotations

import itertools
import random
from collections import deque
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache

__all__ = [
    "AREAS",
    "BASE_MODEL_BLOCKS",
    "BLOCKS",
    "END_TO_END_PROMPT",
    "Block",
    "Configuration",
    "InvalidConfigurationError",
    "Move",
    "Subtask",
    "distances_to_goal",
    "goal_prompt",
    "model_block_count",
    "optimal_distance",
    "pick_command",
    "place_command",
    "sample_configuration",
    "solve",
    "solve_tower",
    "subtasks_for_plan",
]

AREAS: tuple[str, ...] = ("left", "middle", "right")
END_TO_END_PROMPT = "Play Towers of Hanoi"


@dataclass(frozen=True)
class Block:
    """A numbered cube: a higher id is a larger block."""

    id: int
    half_size: float
    colour: str
    rgba: tuple[float, float, float, float]

    @property
    def name(self) -> str:
        """Object name used in the simulator and in data files (``block<id>``)."""
        return f"block{self.id}"


# Half-sizes and colours of the paper (blocks 1-4); blocks 5-7 are ours, continuing its size
# series (+2.5 mm of half-size per block), so towers of up to seven blocks exist. Block 7
# (7 cm) still fits the Panda's open fingers (7.9 cm between the pads). Their colours sit
# between the paper's hues (orange between red and yellow, cyan between green and blue),
# so each block is one hue in the images.
BLOCKS: dict[int, Block] = {
    1: Block(1, 0.0200, "blue", (0.10, 0.25, 0.90, 1.0)),
    2: Block(2, 0.0225, "red", (0.90, 0.10, 0.10, 1.0)),
    3: Block(3, 0.0250, "green", (0.10, 0.75, 0.15, 1.0)),
    4: Block(4, 0.0275, "yellow", (0.95, 0.85, 0.10, 1.0)),
    5: Block(5, 0.0300, "purple", (0.55, 0.15, 0.75, 1.0)),
    6: Block(6, 0.0325, "orange", (1.00, 0.45, 0.05, 1.0)),
    7: Block(7, 0.0350, "cyan", (0.05, 0.80, 0.85, 1.0)),
}
#: Blocks every simulation model holds (ids 1..5): a scene of up to five blocks has them
#: all, so block subsets need no rebuild and the observation arrays have five rows. A
#: scene of six or seven blocks holds blocks 1..n (:func:`model_block_count`).
BASE_MODEL_BLOCKS = 5


def model_block_count(n_blocks: int) -> int:
    """How many blocks (ids 1..k) the simulation of an ``n_blocks`` game holds, and the rows of
    its per-block observation arrays: five up to five blocks, else ``n_blocks``."""
    return max(BASE_MODEL_BLOCKS, int(n_blocks))


class InvalidConfigurationError(ValueError):
    """A configuration breaks the size rule or names unknown blocks or areas."""


def _check_block_ids(ids: Iterable[int]) -> None:
    for b in ids:
        if b not in BLOCKS:
            raise InvalidConfigurationError(
                f"unknown block id {b!r}; valid ids are {sorted(BLOCKS)}"
            )


@dataclass(frozen=True)
class Move:
    """Move the top ``block`` of area ``source`` onto area ``target``.

    ``onto`` is the block it lands on, or ``None`` when ``target`` was empty.
    """

    block: int
    source: str
    target: str
    onto: int | None

    def pick_command(self) -> str:
        return pick_command(self.block)

    def place_command(self) -> str:
        return place_command(self.block, self.onto if self.onto is not None else self.target)

    def __str__(self) -> str:
        dest = f"block{self.onto}" if self.onto is not None else self.target
        return f"move(block{self.block}, {self.source} -> {dest})"


@dataclass(frozen=True)
class Configuration:
    """One stack of block ids per area (``AREAS`` order), each listed bottom to top."""

    stacks: tuple[tuple[int, ...], ...]

    def __post_init__(self) -> None:
        if len(self.stacks) != len(AREAS):
            raise InvalidConfigurationError(
                f"a configuration has one stack per area {AREAS}, got {len(self.stacks)} stacks"
            )
        seen: set[int] = set()
        for area, stack in zip(AREAS, self.stacks, strict=True):
            _check_block_ids(stack)
            for b in stack:
                if b in seen:
                    raise InvalidConfigurationError(f"block {b} appears twice")
                seen.add(b)
            for lower, upper in itertools.pairwise(stack):
                if upper > lower:
                    raise InvalidConfigurationError(
                        f"block {upper} ({BLOCKS[upper].colour}) is larger than block {lower} "
                        f"({BLOCKS[lower].colour}) below it in the {area} area: a block may "
                        "only rest on a larger one"
                    )

    # -- construction -------------------------------------------------------------------
    @classmethod
    def from_mapping(cls, stacks: Mapping[str, Sequence[int]]) -> Configuration:
        """Build from ``{"left": [3, 2, 1], "middle": [], "right": []}`` (bottom to top)."""
        unknown = set(stacks) - set(AREAS)
        if unknown:
            raise InvalidConfigurationError(
                f"unknown area(s) {sorted(unknown)}; valid areas are {list(AREAS)}"
            )
        return cls(tuple(tuple(int(b) for b in stacks.get(a, ())) for a in AREAS))

    @classmethod
    def coerce(cls, value: Configuration | Mapping[str, Sequence[int]]) -> Configuration:
        """Accept a Configuration or its mapping form."""
        if isinstance(value, Configuration):
            return value
        if isinstance(value, Mapping):
            return cls.from_mapping(value)
        raise InvalidConfigurationError(
            f"expected a Configuration or a mapping area -> list of block ids, got {type(value).__name__}"
        )

    @classmethod
    def tower(cls, block_ids: Iterable[int], area: str = "left") -> Configuration:
        """All blocks stacked on ``area``, largest at the bottom."""
        if area not in AREAS:
            raise InvalidConfigurationError(f"unknown area {area!r}; valid areas are {list(AREAS)}")
        ids = sorted(set(block_ids), reverse=True)
        return cls(tuple(tuple(ids) if a == area else () for a in AREAS))

    @classmethod
    def from_assignment(cls, assignment: Mapping[int, str]) -> Configuration:
        """Build the unique valid configuration with each block in the given area."""
        stacks: dict[str, list[int]] = {a: [] for a in AREAS}
        for b in sorted(assignment, reverse=True):
            stacks[assignment[b]].append(b)
        return cls.from_mapping(stacks)

    # -- queries ------------------------------------------------------------------------
    def to_mapping(self) -> dict[str, list[int]]:
        return {a: list(s) for a, s in zip(AREAS, self.stacks, strict=True)}

    @property
    def blocks(self) -> tuple[int, ...]:
        """Block ids present, ascending."""
        return tuple(sorted(b for s in self.stacks for b in s))

    def stack(self, area: str) -> tuple[int, ...]:
        return self.stacks[AREAS.index(area)]

    def area_of(self, block: int) -> str:
        for a, s in zip(AREAS, self.stacks, strict=True):
            if block in s:
                return a
        raise KeyError(f"block {block} is not in this configuration")

    def height_of(self, block: int) -> int:
        """0 for the bottom block of a stack."""
        return self.stack(self.area_of(block)).index(block)

    def below(self, block: int) -> int | str:
        """The block under ``block``, or its area name when it rests on the area."""
        s = self.stack(self.area_of(block))
        i = s.index(block)
        return s[i - 1] if i > 0 else self.area_of(block)

    def top(self, area: str) -> int | None:
        s = self.stack(area)
        return s[-1] if s else None

    def is_clear(self, block: int) -> bool:
        return self.top(self.area_of(block)) == block

    def assignment(self) -> tuple[int, ...]:
        """Area index of each present block, in ascending block-id order."""
        return tuple(AREAS.index(self.area_of(b)) for b in self.blocks)

    def legal_moves(self) -> Iterator[Move]:
        for src in AREAS:
            b = self.top(src)
            if b is None:
                continue
            for dst in AREAS:
                if dst == src:
                    continue
                t = self.top(dst)
                if t is None or t > b:
                    yield Move(b, src, dst, t)

    def move(self, block: int, target: str) -> Configuration:
        """The configuration after moving ``block`` (which must be clear) onto ``target``.

        Raises ``InvalidConfigurationError`` when the block is not clear or the move would
        put it on a smaller block.
        """
        if target not in AREAS:
            raise InvalidConfigurationError(f"unknown area {target!r}; valid areas are {list(AREAS)}")
        if not self.is_clear(block):
            raise InvalidConfigurationError(f"block {block} is not clear")
        stacks = self.to_mapping()
        stacks[self.area_of(block)].remove(block)
        stacks[target].append(block)
        return Configuration.from_mapping(stacks)

    def apply(self, move: Move) -> Configuration:
        return self.move(move.block, move.target)

    def state_vector(self, block_ids: Sequence[int]) -> list[int]:
        """Small int code per block of ``block_ids``: ``area * 8 + height``, ``-1`` if absent.

        This is the ``observation.symbolic_state`` column of collected datasets.
        """
        out = []
        for b in block_ids:
            if b in self.blocks:
                out.append(AREAS.index(self.area_of(b)) * 8 + self.height_of(b))
            else:
                out.append(-1)
        return out

    def key(self) -> str:
        """Stable string id, e.g. ``"L3.2.1|M|R"``."""
        return "|".join(
            a[0].upper() + ".".join(str(b) for b in s) for a, s in zip(AREAS, self.stacks, strict=True)
        )

    def __str__(self) -> str:
        return "  ".join(f"{a}:{list(s)}" for a, s in zip(AREAS, self.stacks, strict=True))


def pick_command(block: int) -> str:
    """``"Pick the blue block."``"""
    return f"Pick the {BLOCKS[block].colour} block."


def place_command(block: int, target: int | str) -> str:
    """``"Place the blue block in the left area."`` or ``"... on the red block."``"""
    colour = BLOCKS[block].colour
    if isinstance(target, str):
        if target not in AREAS:
            raise ValueError(f"unknown area {target!r}; valid areas are {list(AREAS)}")
        return f"Place the {colour} block in the {target} area."
    return f"Place the {colour} block on the {BLOCKS[target].colour} block."


def goal_prompt(goal: Configuration) -> str:
    """The task text of a game towards ``goal``: the paper's ``"Play Towers of Hanoi"`` for
    its goal (the tower on the right area), else that text with the goal in the commands'
    words, e.g. ``"Play Towers of Hanoi: the green block in the middle area, the red block
    on the green block, the blue block on the red block."``"""
    if goal == Configuration.tower(goal.blocks, "right"):
        return END_TO_END_PROMPT
    parts = []
    for area, stack in zip(AREAS, goal.stacks, strict=True):
        for i, b in enumerate(stack):
            where = f"in the {area} area" if i == 0 else f"on the {BLOCKS[stack[i - 1]].colour} block"
            parts.append(f"the {BLOCKS[b].colour} block {where}")
    return f"{END_TO_END_PROMPT}: {', '.join(parts)}."


@dataclass(frozen=True)
class Subtask:
    """One evaluation sub-task: ``kind`` is ``"pick"`` or ``"place"``."""

    kind: str
    move_index: int
    move: Move

    @property
    def command(self) -> str:
        return self.move.pick_command() if self.kind == "pick" else self.move.place_command()


def subtasks_for_plan(plan: Sequence[Move]) -> list[Subtask]:
    """Two sub-tasks (pick, place) per move."""
    return [Subtask(kind, i, m) for i, m in enumerate(plan) for kind in ("pick", "place")]


def _check_same_blocks(a: Configuration, b: Configuration) -> None:
    if a.blocks != b.blocks:
        raise InvalidConfigurationError(
            f"initial and goal configurations hold different blocks: {list(a.blocks)} vs {list(b.blocks)}"
        )


def _neighbours(assign: tuple[int, ...]) -> Iterator[tuple[int, ...]]:
    """Assignments reachable in one legal move (index = rank by size, smallest first)."""
    tops: list[int | None] = [None, None, None]
    for i in range(len(assign) - 1, -1, -1):  # smallest index last: ends as top
        tops[assign[i]] = i
    for src in range(3):
        i = tops[src]
        if i is None:
            continue
        for dst in range(3):
            if dst != src and (tops[dst] is None or tops[dst] > i):
                yield (*assign[:i], dst, *assign[i + 1:])


@lru_cache(maxsize=64)
def _distances(goal_assign: tuple[int, ...]) -> dict[tuple[int, ...], int]:
    dist = {goal_assign: 0}
    queue = deque([goal_assign])
    while queue:
        s = queue.popleft()
        d = dist[s] + 1
        for n in _neighbours(s):
            if n not in dist:
                dist[n] = d
                queue.append(n)
    return dist


def distances_to_goal(goal: Configuration) -> dict[tuple[int, ...], int]:
    """Optimal number of moves to ``goal`` from every valid configuration of its blocks.

    Keys are :meth:`Configuration.assignment` tuples. Moves are reversible, so this is a
    breadth-first search from the goal (``3 ** n`` states; cached per goal).
    """
    return _distances(goal.assignment())


def optimal_distance(config: Configuration, goal: Configuration) -> int:
    _check_same_blocks(config, goal)
    return distances_to_goal(goal)[config.assignment()]


def solve_tower(n_or_ids: int | Sequence[int], source: str = "left", target: str = "right") -> list[Move]:
    """The classic recursive solution for a standard tower (``2 ** n - 1`` moves)."""
    ids = list(range(1, n_or_ids + 1)) if isinstance(n_or_ids, int) else sorted(n_or_ids)
    if source not in AREAS or target not in AREAS or source == target:
        raise ValueError(f"source and target must be two different areas of {list(AREAS)}")
    spare = next(a for a in AREAS if a not in (source, target))
    moves: list[Move] = []
    tops: dict[str, list[int]] = {a: [] for a in AREAS}
    tops[source] = sorted(ids, reverse=True)

    def rec(k: int, src: str, dst: str, via: str) -> None:
        if k < 0:
            return
        rec(k - 1, src, via, dst)
        b = tops[src].pop()
        onto = tops[dst][-1] if tops[dst] else None
        tops[dst].append(b)
        moves.append(Move(b, src, dst, onto))
        rec(k - 1, via, dst, src)

    rec(len(ids) - 1, source, target, spare)
    return moves


def solve(initial: Configuration, goal: Configuration) -> list[Move]:
    """An optimal move sequence from ``initial`` to ``goal`` (any valid pair, same blocks).

    Follows the breadth-first distance field of the goal; ties are broken by the order of
    :meth:`Configuration.legal_moves` (source area, then target area), so the result is
    deterministic. Fast for up to ~10 blocks (``3 ** 10`` states).
    """
    _check_same_blocks(initial, goal)
    dist = distances_to_goal(goal)
    plan: list[Move] = []
    config = initial
    while config != goal:
        d = dist[config.assignment()]
        for m in config.legal_moves():
            nxt = config.apply(m)
            if dist[nxt.assignment()] == d - 1:
                plan.append(m)
                config = nxt
                break
    return plan


def sample_configuration(
    block_ids: Sequence[int],
    rng: random.Random | int | None = None,
    exclude: Iterable[Configuration] = (),
) -> Configuration:
    """A uniformly random valid configuration of ``block_ids`` (seeded), not in ``exclude``."""
    _check_block_ids(block_ids)
    r = rng if isinstance(rng, random.Random) else random.Random(rng)
    excluded = set(exclude)
    if len(excluded) >= 3 ** len(set(block_ids)):
        raise InvalidConfigurationError("every configuration is excluded")
    while True:
        config = Configuration.from_assignment({b: r.choice(AREAS) for b in block_ids})
        if config not in excluded:
            return config
