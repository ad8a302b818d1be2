"""What the NSM agent does between sub-steps and operators: plans, hand-overs, recoveries.

:class:`PlanFlow` is the part of :class:`~nsm_agent.agent.core.NSMAgent` that starts
operators (aimed by the grasp search), hands over from one sub-step to the next and from one
operator to the next (checking the rest of the plan against what is seen), recovers failed
sub-steps, and replans: a stray block put back first, a scene without a plan looked at again,
then planned from its nearest legal configuration.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from nsm_agent.agent.failures import AgentFailure, Failure, FailureKind
from nsm_agent.agent.recovery import HOLD, Mode
from nsm_agent.agent.tracker import fingers_on
from nsm_agent.skills.demonstrations import SUBSTEPS
from nsm_agent.world import block_name

__all__ = ["PlanFlow"]


class PlanFlow:
    """Plan-level decisions of the NSM agent (a mixin: the agent's parts are its attributes)."""

    config: Any
    recovery: Any
    tracker: Any
    planner: Any
    executor: Any
    grasp_search: Any
    positions: dict[int, np.ndarray]
    half: dict[int, float]

    # -- planning ------------------------------------------------------------------------------------
    def replan(self, reason: str, tries: int = 0) -> None:
        """Plan from what is seen; mid-episode a stray block is put back first, and no plan first
        holds still to look again (``recovery.reperceive_tries`` times), then plans from the
        nearest configuration."""
        from nsm_agent.symbolic.planners import PlannerError

        if reason != "start" and self.config.recovery.replace_stray and self._replace_stray_block():
            return
        nearest = False
        try:
            plan = self.planner.plan(self.positions)
            self.nearest = False
        except PlannerError as err:
            if reason != "start" and self.recovery.may_look_again(tries):
                self._event("reperceive", f"no plan from the perceived state ({err}); holding still to look again")
                self.tracker.forget()
                self.recovery.look_again(reason, tries + 1)
                return
            plan = self._plan_from_nearest_configuration(reason, err)
            nearest = True
        self.plan = list(plan.steps)
        self.step_index = 0
        self._record["plans"].append({"step": self.t, "reason": reason, "planner": plan.planner,
                                      "plan": [str(s) for s in self.plan],
                                      **({"grounding": "nearest configuration"} if nearest else {})})
        if not self.plan:
            self.recovery.finish()
            return
        self._start_operator()

    def _plan_from_nearest_configuration(self, reason: str, err: Exception):
        """The last resort when the perceived poses ground to a state with no plan; until a plan
        from the perceived poses is found again, the rest of the plan is checked against the
        nearest configuration too."""
        from nsm_agent.symbolic.planners import PlannerError

        if not self.config.planning.nearest_configuration:
            raise AgentFailure(f"planning from the perceived state failed ({reason}): {err}") from err
        try:
            plan = self.planner.plan(self.positions, nearest=True)
        except PlannerError as nearest_err:
            raise AgentFailure(f"planning from the perceived state failed ({reason}): {err}; "
                               f"from the nearest configuration: {nearest_err}") from err
        config = self.planner.nearest(self.positions)
        self._event("nearest-configuration", f"no plan from the perceived poses ({err}); planned from the nearest "
                                             f"configuration {config}")
        self.nearest = True
        return plan

    def _replace_stray_block(self) -> bool:
        """Start putting a block that is off what it stands on back onto it."""
        trusted = {b: b not in self.tracker.anchors and self.tracker.fresh(b) for b in self.positions}
        stray = self.planner.stray(self.positions, trusted, self.config.recovery.stray_radius_m)
        if stray is None:
            return False
        self._event("re-place", f"{block_name(stray.block)} is {100 * stray.off_m:.1f} cm off {stray.support} (the "
                                f"{stray.area} area's stack in the nearest configuration): putting it back onto it")
        self.recovery.count(f"{block_name(stray.block)} off {stray.support}")
        self.replacing = True
        self.moved, self.onto = stray.block, stray.support
        self._start_reach()
        return True

    def _start_operator(self) -> None:
        action, moved, onto = self.planner.step_roles(self.plan[self.step_index])
        if moved is None or onto is None:
            raise AgentFailure(f"the learned action {action} has no moved/onto roles to execute")
        self.moved, self.onto = moved, onto
        self._start_reach()

    def _start_reach(self) -> None:
        """Start the reach-pick of the moved block, aimed where the grasp search says."""
        tries, step = self.grasp_search.aim(self.moved, self.half[self.moved])
        if step:
            self._event("grasp-search", f"{block_name(self.moved)} missed {tries} time(s) in a row at its estimate: "
                                        f"aiming {1000 * step:+.0f} mm along the agentview viewing direction")
        self.executor.start(SUBSTEPS[0])

    # -- hand-over and recovery --------------------------------------------------------------------
    def _advance(self, obs: Mapping[str, np.ndarray]) -> None:
        current = self.executor.substep
        if current == "grasp" and self._checks_grasps and \
                not fingers_on(obs["state"], self.half[self.moved], self.config.tracking):
            self.recover(Failure(FailureKind.NOT_HELD, f"grasp of {block_name(self.moved)} failed: it is not in "
                                                       "the gripper"))
            return
        if current == "grasp":  # it holds: the search for this block is over
            self.grasp_search.held(self.moved)
        if self.executor.start_next():
            return
        if self.replacing:
            self.replacing = False
            self.replan(f"put {block_name(self.moved)} back onto {self.onto}")
            return
        self.step_index += 1
        if self.config.planning.replan_each_operator and not self._rest_of_plan_valid():
            self._event("replan", "the perceived state left the plan")
            self.replan("the perceived state left the plan")
        elif self.step_index >= len(self.plan):
            self.recovery.finish()
        else:
            self._start_operator()

    def _rest_of_plan_valid(self) -> bool:
        return self.planner.reaches_goal(self.positions, self.plan[self.step_index:], also_nearest=self.nearest)

    def recover(self, failure: Failure) -> None:
        """A failed sub-step: back off (open, rise), then replan from what is seen."""
        self._event("recover", failure.reason)
        self.grasp_search.failed(self.moved, failure.kind.missed_grasp, self.tracker)
        self.tracker.doubt(self.moved)  # the failed sub-step may have moved it: look again
        self.replacing = False  # a re-place that failed is looked at again at the replan
        self.recovery.fail(failure)

    def _continue(self, obs: Mapping[str, np.ndarray], reason: str, tries: int = 0) -> np.ndarray:
        """Replan, then the first action of what it starts (holding still if it starts nothing)."""
        self.replan(reason, tries=tries)
        if self.recovery.mode is not Mode.ACT:
            return HOLD.copy()
        action = self.executor.step(self.features(obs["state"]))
        return HOLD.copy() if action is None else action

    def _back_off(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        action = self.recovery.back_off(self.table_z, float(obs["state"][2]), self.tracker.windows_full())
        return self._continue(obs, self.recovery.reason) if action is None else action

    def _hold_to_look(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        if self.recovery.hold_to_look():
            return HOLD.copy()
        return self._continue(obs, self.recovery.reason, tries=self.recovery.tries)
