"""The evaluation detector: geometric predicates and sub-task progress.

Used only for evaluation (it fills the step ``info``); agents never see it. Thresholds
are the research code's (``FACTS.md``):

- ``on(a, b)``: xy distance of the centres < 0.03 m and ``0.001 < z_a - z_b < dz_max``,
  where ``b`` is a block centre or an area's top-surface centre. ``dz_max`` is 0.055 m,
  widened to ``h_a + h_b + 0.0025`` for the pairs of our fifth, larger block whose
  resting height difference exceeds it.
- ``grasped(x)``: both finger pads touch ``x`` (the research code accepted either pad;
  both is stricter).
- gripper open: finger joint gap > 0.075 m.
- a block counts as *settled* when it is not grasped and moves slower than 0.05 m/s.

Progress rule. Let ``C`` be the last settled valid configuration (every block on an area
or a block) and ``d(C)`` its optimal distance to the goal. A *pick* is progress when the
grasped block has, in ``C``, a legal move that lowers ``d``; a *place* is progress when the
blocks settle in a configuration ``C'`` with ``d(C') = d(C) - 1`` (a block let go above its
support is followed until it lands: settled blocks that form no valid configuration yet
leave ``C`` pending, not lost). So whenever the optimal
continuation is not unique, any move that reduces the optimal distance counts. The number
of completed sub-tasks is the high-water mark of ``2 * (d(C0) - d(C)) + [holding a block
whose pick was progress]``; ``subtasks_total = 2 * d(C0)``. A block that settles on a
smaller block is a violation (an illegal move).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from hanoi_env.task import AREAS, BLOCKS, Configuration, Move, distances_to_goal, solve

ON_XY_MAX = 0.03
ON_DZ_MIN = 0.001
ON_DZ_MAX = 0.055
SETTLED_SPEED = 0.05


def on_dz_max(block: int, support: int | str) -> float:
    """Upper bound of ``z_block - z_support`` for ``on(block, support)``."""
    if isinstance(support, str):
        return ON_DZ_MAX
    return max(ON_DZ_MAX, BLOCKS[block].half_size + BLOCKS[support].half_size + 0.0025)


def is_on(pos_a: np.ndarray, pos_b: np.ndarray, dz_max: float = ON_DZ_MAX) -> bool:
    dz = pos_a[2] - pos_b[2]
    return bool(np.hypot(*(pos_a[:2] - pos_b[:2])) < ON_XY_MAX and ON_DZ_MIN < dz < dz_max)


@dataclass(frozen=True)
class WorldView:
    """What the detector reads from the simulator at one step."""

    block_pos: Mapping[int, np.ndarray]
    block_speed: Mapping[int, float]
    area_pos: Mapping[str, np.ndarray]
    grasped: frozenset[int]
    finger_gap: float


def supports(view: WorldView) -> dict[int, int | str | None]:
    """For each block, the block or area it rests on (``None`` if none)."""
    out: dict[int, int | str | None] = {}
    for b, p in view.block_pos.items():
        best: tuple[float, int | str] | None = None
        candidates: list[tuple[int | str, np.ndarray]] = [(a, view.area_pos[a]) for a in AREAS]
        candidates += [(o, q) for o, q in view.block_pos.items() if o != b]
        for s, q in candidates:
            if is_on(p, q, on_dz_max(b, s)):
                dz = p[2] - q[2]
                if best is None or dz < best[0]:
                    best = (dz, s)
        out[b] = None if best is None else best[1]
    return out


def configuration_from_supports(sup: Mapping[int, int | str | None]) -> Configuration | None:
    """The configuration the support relation describes, if it is a valid one."""
    stacks: dict[str, list[int]] = {a: [] for a in AREAS}
    above: dict[int | str, int] = {}
    for b, s in sup.items():
        if s is None or s in above:
            return None
        above[s] = b
    for a in AREAS:
        cur: int | str = a
        while cur in above:
            cur = above[cur]
            stacks[a].append(cur)
    if sum(len(s) for s in stacks.values()) != len(sup):
        return None
    try:
        return Configuration.from_mapping(stacks)
    except ValueError:
        return None


@dataclass
class ProgressTracker:
    """Follows an episode against a goal; see the module docstring for the rule."""

    initial: Configuration
    goal: Configuration
    config: Configuration = field(init=False)
    held: int | None = field(init=False, default=None)
    pick_counted: bool = field(init=False, default=False)
    completed: int = field(init=False, default=0)
    violation: str | None = field(init=False, default=None)
    steps_since_progress: int = field(init=False, default=0)
    # a block let go that had not yet landed in a valid configuration when it first settled
    landing: int | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        self._plan_key: tuple | None = None
        self._plan: tuple[Move | None, bool] = (None, False)
        self._dist = distances_to_goal(self.goal)
        self.config = self.initial
        self.d0 = self.distance(self.initial)
        self.total = 2 * self.d0

    def distance(self, config: Configuration) -> int:
        return self._dist[config.assignment()]

    @property
    def success(self) -> bool:
        return self.config == self.goal and self.held is None

    def _progressing_pick(self, block: int) -> bool:
        if not self.config.is_clear(block):
            return False
        d = self.distance(self.config)
        return any(
            m.block == block and self.distance(self.config.apply(m)) == d - 1
            for m in self.config.legal_moves()
        )

    def current_command(self) -> str | None:
        """The next command of an optimal plan from the tracked state (None when done)."""
        move, placing = self._next()
        if move is None:
            return None
        return move.place_command() if placing else move.pick_command()

    def next_move(self) -> Move | None:
        """The move an optimal plan makes next from the tracked state: the held block's
        progressing placement once its pick counted, else the plan's first move (None when
        done). The dense reward shapes towards it (:mod:`hanoi_env.rewards`)."""
        return self._next()[0]

    def _next(self) -> tuple[Move | None, bool]:
        """:meth:`_plan_move`, recomputed only when the tracked state changes."""
        key = (self.config, self.held, self.pick_counted)
        if self._plan_key != key:
            self._plan_key, self._plan = key, self._plan_move()
        return self._plan

    def _plan_move(self) -> tuple[Move | None, bool]:
        """The next move, and whether its pick is done (the next command places it)."""
        if self.held is not None and self.pick_counted:
            d = self.distance(self.config)
            for m in self.config.legal_moves():
                if m.block == self.held and self.distance(self.config.apply(m)) == d - 1:
                    return m, True
        if self.config == self.goal:
            return None, False
        return solve(self.config, self.goal)[0], False

    def update(self, view: WorldView) -> int:
        """Advance on one step's view; returns how many sub-tasks were newly completed."""
        grasped = [b for b in view.grasped if b in view.block_pos]
        if self.held is None and len(grasped) == 1:
            self.held = grasped[0]
            self.landing = None
            self.pick_counted = self._progressing_pick(self.held)
        elif self.held is not None and self.held not in view.grasped:
            if self._all_settled(view):
                self._settle(view)
        elif self.landing is not None and self._all_settled(view):
            self._land(view)
        score = 2 * (self.d0 - self.distance(self.config)) + int(self.held is not None and self.pick_counted)
        gained = max(0, score - self.completed)
        self.completed = max(self.completed, score)
        self.steps_since_progress = 0 if gained else self.steps_since_progress + 1
        return gained

    @staticmethod
    def _all_settled(view: WorldView) -> bool:
        return all(view.block_speed[b] < SETTLED_SPEED for b in view.block_pos)

    def _settle(self, view: WorldView) -> None:
        block = self.held
        assert block is not None
        self.held = None
        self.pick_counted = False
        self.landing = block
        self._land(view)

    def _land(self, view: WorldView) -> None:
        """Take the configuration the released block landed in, once the blocks form one.

        Slow enough to count as settled is not yet resting: a block let go a few millimetres
        above its support is still on its way down (and on nothing) at that step, so the
        tracker keeps looking until the blocks form a valid configuration or the block is
        grasped again.
        """
        block = self.landing
        assert block is not None
        sup = supports(view)
        s = sup.get(block)
        if isinstance(s, int) and s < block:
            self.violation = (
                f"block {block} ({BLOCKS[block].colour}) placed on the smaller block {s} "
                f"({BLOCKS[s].colour})"
            )
        new = configuration_from_supports(sup)
        if new is not None:
            self.config = new
            self.landing = None

    def info(self) -> dict:
        return {
            "success": self.success,
            "is_success": self.success,
            "subtasks_completed": self.completed,
            "subtasks_total": self.total,
            "advancement": self.completed / self.total if self.total else 1.0,
            "current_command": self.current_command(),
            "violation": self.violation,
            "symbolic_state": self.config.to_mapping(),
            "steps_since_progress": self.steps_since_progress,
        }
