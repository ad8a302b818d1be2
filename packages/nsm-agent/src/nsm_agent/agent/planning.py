"""Planning from what the agent sees: problems, replans, the nearest configuration, strays.

The start and every replan ground the tracked block positions with the learned domain's
predicates and plan to the goal. A scene that grounds to a state with no plan (a block where
no demonstration put one grounds to no support) is planned from the configuration nearest to
what is seen (:func:`~nsm_agent.world.nearest_configuration`). After each operator the rest
of the plan is checked against what is seen. A block off what it stands on in the nearest
configuration is a stray: the evaluation's ``on(a, b)`` needs centres within 3 cm, and the
learned grounding, which only ever saw blocks on areas and stacks, may ground it anywhere.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from nsm_agent.agent.config import PlanningConfig
from nsm_agent.world import block_name, configuration_poses, nearest_configuration, object_poses

__all__ = ["LearnedStacking", "PlanFinder", "Stray"]

MAX_ORDERED_STACK = 8  # blocks in one area that a legal order is searched for (8! orders at most)


@dataclass(frozen=True)
class Stray:
    """A block off its support in the nearest configuration."""

    block: int
    support: str  # an area name or a block name
    area: str  # the area whose stack it tops
    off_m: float  # xy distance from the support's centre


class LearnedStacking:
    """Which block may stand on which, by the learned domain: the static atoms of the
    stacking action's precondition over its moved and onto roles, grounded with the upper
    block as moved and the lower as onto, must hold in the scene's static facts."""

    def __init__(self, domain: Any):
        self.domain = domain
        statics = {p.name for p in domain.domain.statics}
        action = next((a for a in domain.domain.actions if a.roles.moved is not None and a.roles.onto is not None),
                      None)
        self.action = action
        roles = set() if action is None else {action.roles.moved, action.roles.onto}
        self.atoms = () if action is None else tuple(
            a for a in action.pre if a.predicate in statics and a.args and set(a.args) <= roles)

    def allows(self, facts: frozenset, upper: int, lower: int) -> bool:
        """Whether block ``upper`` may stand on block ``lower`` given the scene's ``facts``."""
        if self.action is None:
            return True
        binding = [""] * self.action.arity
        binding[self.action.roles.moved - 1] = block_name(upper)
        binding[self.action.roles.onto - 1] = block_name(lower)
        return all(atom.ground(binding) in facts for atom in self.atoms)

    def order(self, facts: frozenset, blocks: Sequence[int]) -> list[int]:
        """The legal order of ``blocks`` (bottom to top) nearest to the given one (fewest pairs
        swapped); the given order where none is legal or the stack is too tall to search."""
        blocks = list(blocks)
        if len(blocks) < 2 or len(blocks) > MAX_ORDERED_STACK:
            return blocks
        rank = {b: i for i, b in enumerate(blocks)}

        def swaps(order: tuple[int, ...]) -> int:
            return sum(rank[a] > rank[b] for i, a in enumerate(order) for b in order[i + 1:])

        legal = [o for o in itertools.permutations(blocks)
                 if all(self.allows(facts, o[i + 1], o[i]) for i in range(len(o) - 1))]
        return list(min(legal, key=swaps)) if legal else blocks


class PlanFinder:
    """Plans with the learned domain from tracked positions (see the module docstring)."""

    def __init__(self, domain: Any, areas: Mapping[str, Mapping[str, Any]], half: Mapping[int, float],
                 goal: Mapping[str, Sequence[int]], config: PlanningConfig):
        self.domain = domain
        self.areas = areas
        self.half = dict(half)
        self.config = config
        self.goal_facts = domain.ground_goal(configuration_poses(goal, self.half, areas))
        self.stacking = LearnedStacking(domain)

    def nearest(self, positions: Mapping[int, np.ndarray]) -> dict[str, list[int]]:
        """The legal configuration nearest to ``positions`` (stacks ordered by the learned rule)."""
        facts = self.domain.ground_state(object_poses(positions, self.half, self.areas))
        return nearest_configuration(
            positions, self.half, self.areas, order=lambda ids: self.stacking.order(facts, ids)
        )

    def problem(self, positions: Mapping[int, np.ndarray], nearest: bool = False) -> str:
        """The planning problem from ``positions``, or (``nearest``) from their nearest configuration."""
        if nearest:
            poses = configuration_poses(self.nearest(positions), self.half, self.areas)
        else:
            poses = object_poses(positions, self.half, self.areas)
        return self.domain.make_problem(self.domain.ground_state(poses), self.goal_facts, sorted(poses))

    def plan(self, positions: Mapping[int, np.ndarray], nearest: bool = False):
        """A plan from ``positions`` (raises the planners' ``PlannerError`` when there is none)."""
        return self.domain.plan(self.problem(positions, nearest), planner=self.config.planner)

    def reaches_goal(self, positions: Mapping[int, np.ndarray], steps: Sequence[Any], also_nearest: bool) -> bool:
        """Whether ``steps`` still reach the goal from ``positions`` (or, ``also_nearest``, from their
        nearest configuration)."""
        from nsm_agent.symbolic.planners import InvalidPlanError
        from nsm_agent.symbolic.planners.validate import validate_plan

        for nearest in (False, True) if also_nearest else (False,):
            try:
                validate_plan(self.domain.domain_pddl, self.problem(positions, nearest), steps)
            except InvalidPlanError:
                continue
            return True
        return False

    def stray(self, positions: Mapping[int, np.ndarray], trusted: Mapping[int, bool], radius_m: float) -> Stray | None:
        """The first stack top of the nearest configuration farther than ``radius_m`` from its support.

        Only the top of a stack can be lifted straight off; a block not ``trusted`` (kept where
        it was put down, or its estimate not yet refreshed) is not evidence enough.
        """
        for area, stack in self.nearest(positions).items():
            if not stack:
                continue
            b = stack[-1]
            if not trusted[b]:
                continue
            support = block_name(stack[-2]) if len(stack) > 1 else area
            centre = positions[stack[-2]][:2] if len(stack) > 1 else np.asarray(self.areas[area]["position"][:2])
            off = float(np.linalg.norm(positions[b][:2] - centre))
            if off > radius_m:
                return Stray(b, support, area, off)
        return None

    def step_roles(self, step: Any) -> tuple[str, int | None, str | None]:
        """The learned action of a plan step, its moved block id and what it goes onto."""
        roles = self.domain.step_objects(step)
        moved = None if roles.moved is None else int(roles.moved.removeprefix("block"))
        return roles.action, moved, roles.onto
