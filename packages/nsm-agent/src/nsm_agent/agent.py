"""The neuro-symbolic agent: perceive, ground, plan, and execute learned skills.

At reset it perceives every block of the task from the two cameras, grounds the start
(perceived poses) and the goal (the reset info's configuration stacked on the areas)
with the learned domain's predicates, and plans. Each plan step is one learned operator,
executed as four diffusion sub-policies (reach-pick, grasp, reach-place, release) whose
learned terminations hand over to the next. After a grasp it checks that the block came
along, and while it carries one that the fingers did not close on nothing; a failed grasp
or a sub-step that does not terminate in time is recovered by backing off (open, rise straight up: a fixed motion, not a skill) and planning again
from what it then sees; a grasp that missed is retried aimed off the estimate along the
agentview camera's viewing direction (GRASP_SEARCH), never at the same estimate again. After each operator it re-perceives, checks
that the rest of the plan still reaches the goal from the perceived state, and replans
from perception when it does not (a dropped or pushed block). The plan and every replan
are in :meth:`NSMAgent.episode_record`, which the harness stores in the episode row.
A replan that finds no plan from what it sees (a block still rolling after a knock, a stale
estimate) holds still and looks again a few times; still without one, it plans from the
configuration nearest to what it sees (a block where no demonstration put one, between
two areas, grounds to no support) before the episode ends with that reason. Before a
mid-episode replan, a block off what it stands on in the nearest configuration (off every
area, or beside the block it was put onto) is first put back onto it.

It sees what a VLA sees: both 256x256 images, ``state`` (8,) and the reset info's task
(``blocks``, ``goal``); never privileged poses or the detector.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from nsm_agent.model import ModelError, NSMModel, read_manifest, resolve_model_dir
from nsm_agent.skills.demonstrations import SUBSTEPS
from nsm_agent.skills.features import skill_features
from nsm_agent.world import (
    align_stacks,
    block_name,
    configuration_poses,
    nearest_configuration,
    object_poses,
    top_of,
)

__all__ = ["AgentFailure", "NSMAgent", "PerceptionError"]

HOLD = np.array([0, 0, 0, 0, 0, 0, -1], dtype=np.float32)
BACK_OFF_HEIGHT = 0.18  # m above the table: inside the demonstrations' start heights (0.90-1.04 m)
BACK_OFF_STEPS = 60
# A replan that finds no plan from the perceived state holds still this many steps with fresh
# estimates and tries again, up to REPERCEIVE_TRIES times: a block just knocked or dropped is
# still moving, and the median window still holds where it was.
REPERCEIVE_STEPS = 15
REPERCEIVE_TRIES = 3
# Grip site to block centre (m) within which the fingers hide a block from both cameras: in
# the shipped model's runs estimates of a resting block drifted 5-10 mm as the hand closed in.
OCCLUSION_RADIUS = 0.06
# Fingers this much closer than the moved block is wide hold nothing: holding a block, the
# aperture (state[6] - state[7]) equals its width within a millimetre; closed on nothing it
# falls to about 1 mm. Without this check a grasp that missed lifted the empty hand for the
# whole sub-step timeout (in a traced game 58 cm up) before the recovery began.
EMPTY_GRASP_MARGIN = 0.01
# Fingers at most this much wider than the moved block are on it (contact, or about to
# be): from then on the block follows the grip site (see NSMAgent._perceive).
HOLD_MARGIN = 0.006
# A sub-policy whose arm and fingers stood still this many steps (within STALL_MOTION_M)
# while its termination said at least STALL_DONE_PROBABILITY has done what it will do: it
# hands over instead of waiting for the timeout. Traced: a 4-block game's reach for block 4
# stopped 2 mm higher over its centre than the demonstrations end (the controller does not
# follow the policy's last 1-2 mm commands), its termination stayed at 0.2-0.3, and the
# reach timed out three times, each retried the same way.
# A still reach-pick hands over at any termination: the grasp after it is checked by the
# aperture anyway (a miss is recovered at once). Traced: 3-block seeds 6 and 14 of the
# acceptance run stood at the block with the termination at 0.05-0.1 and timed out three
# times in a row; handing over, both finish. Releasing mid-air drops a block, so the other
# sub-steps keep the threshold. A reach-pick that has arrived (grip site within
# REACH_ARRIVED_M of where it aims: the block centre, see GRASP_SEARCH) hands over after
# REACH_ARRIVED_STALL_STEPS still steps: in the 50 5-block games of the acceptance run 187
# reach-picks stood still the full 25 steps before handing over (1-9 a game), and the three
# games that ran out of steps stopped at 61 of 62 sub-tasks with 5-9 such waits each. Not
# arrived, it waits the full STALL_STEPS: reaches also pause 10-20 steps on the way (a trial
# that handed over after any 10 still steps closed the fingers in mid-air 8 times in one
# 5-block game).
STALL_STEPS = 25
REACH_ARRIVED_STALL_STEPS = 10
REACH_ARRIVED_M = 0.015
STALL_MOTION_M = 0.002
STALL_DONE_PROBABILITY = {"reach_pick": 0.0, "grasp": 0.15, "reach_place": 0.15, "release": 0.15}
# A block the agent put down stays where it let go of it (the grip site plus the grasp
# offset) while fresh estimates agree with that within PLACED_TRUST_M; after
# PLACED_DOUBT_FRAMES frames in a row further off (knocked, fallen) perception takes over.
# Traced: block 1 put on top of a 3-high stack in the middle was seen 35 mm off (both
# cameras, every frame), and 8 grasps in a row closed beside it.
PLACED_TRUST_M = 0.05
PLACED_DOUBT_FRAMES = 10
# The blocks beneath a block the fingers close on (centres within SUPPORT_RADIUS_M in xy,
# lower) are anchored the same way, where they were seen while covered: uncovered, a block
# can be seen far off where the collection rarely showed one alone. Traced (3-block seed 46
# of the acceptance run): block 3 seen within 1 mm under block 2, then 23-26 mm off on every
# agentview frame once block 2 was lifted (its true position unchanged); the next grasp of it
# closed off-centre and the game made no more progress.
SUPPORT_RADIUS_M = 0.05
# The top block of a stack of the nearest configuration (world.nearest_configuration) farther
# than STRAY_RADIUS_M (xy) from what it stands on there (the block beneath, or the area's
# centre) is off it: the evaluation's on(a, b) needs centres within 3 cm (FACTS.md), and the
# learned grounding, which only ever saw blocks on areas and stacks, may ground it on
# something or on nothing. Before a mid-episode replan the agent puts such a block back onto
# its support with its skills. Traced (5-block games): a grasp that timed out dropped block 4
# 11 cm from the middle area's centre, the perceived poses grounded it on the middle, the plan
# went on without it, and the evaluation saw no progress for 750 steps (seed 8); block 4, put
# onto block 5, landed on the table 6 cm beside it, and no plan was found (seeds 1 and 7).
# Starts (1 cm noise) and the skills' placements lie well within 2.5 cm.
STRAY_RADIUS_M = 0.025


# A grasp whose fingers closed on less than the block's width (or on nothing) missed a block
# that perception puts where it is not; retried at the same estimate it misses the same way
# (every such grasp failure in the shipped model's acceptance runs: 5-block seeds 10 and 38
# closed on block 1's edge 8 times each, 4-block random seeds 33 and 46, 5-block seeds 17 and
# 45, none ever followed by a grasp that held). The n-th retry of a block aims
# GRASP_SEARCH[n % len] of its half size off the estimate along the agentview camera's
# horizontal viewing direction (its optical axis, from the learned camera model: see
# horizontal_viewing_direction), the direction a single static camera resolves worst (5-block
# seeds 10 and 38: every block of a tower 23 mm off the area centre along it was perceived
# 13-32 mm off along it, and 0-5 mm across it). Fingers that close onto the block's width after
# a shifted aim move the block's estimate, and those of the blocks beneath it (one stack), by
# the same shift; if the grasp then misses, the blocks beneath go back. Only a grasp that holds
# (its sub-step hands over with the block in the fingers) ends the block's search: fingers
# passing its width on their way closed do not (they did in e29f301, whose every retry of a
# block then aimed +1 half size: 4-block random seed 46 missed block 2 nine times at +22 mm).
GRASP_SEARCH = (0.0, 1.0, -1.0, 2.0, -2.0)


# A sub-step that runs TIMEOUT_FACTOR times longer than the longest demonstration of it (at
# least TIMEOUT_FLOOR steps, at most ``substep_timeout``) has failed. Traced (5-block seed 8,
# one 200-step timeout for every sub-step): a grasp of block 4 that demonstrations end in
# 20-40 frames pushed it 10 cm across the table before it timed out.
TIMEOUT_FACTOR = 2.0
TIMEOUT_FLOOR = 40


def substep_timeouts(skills_summary: Mapping[str, Any], cap: int) -> dict[str, int]:
    """Each sub-step's timeout from the demonstrations' longest (``frames_max`` in the skills'
    training summary); ``cap`` for all where the model does not record it (trained before)."""
    per_substep = skills_summary.get("per_substep", {})
    timeouts = {}
    for substep in SUBSTEPS:
        longest = per_substep.get(substep, {}).get("frames_max")
        timeouts[substep] = cap if longest is None else min(cap, max(TIMEOUT_FLOOR, math.ceil(TIMEOUT_FACTOR * longest)))
    return timeouts


def horizontal_viewing_direction(projection: np.ndarray) -> np.ndarray:
    """Unit xy vector of a 3x4 camera matrix's optical axis (``P = K [R | t]``: its third row's
    first three entries, signed by ``det(P[:, :3])``, point from the camera into the scene)."""
    P = np.asarray(projection, dtype=np.float64)
    axis = np.sign(np.linalg.det(P[:, :3])) * P[2, :3]
    return axis[:2] / np.linalg.norm(axis[:2])


class AgentFailure(RuntimeError):
    """The episode cannot go on (its message is the reason the harness records)."""


class PerceptionError(AgentFailure):
    """A block of the task that neither camera shows."""


class NSMAgent:
    """Learned PDDL domain + planner + perception + diffusion skills (see the module docstring).

    Options (``hanoi-bench run --agent nsm --agent-opt KEY=VALUE``): ``model`` (a model
    directory; default ``$NSM_AGENT_MODEL`` or the shipped one), ``planner`` (``auto``,
    ``fast-downward``, ``pyperplan``, ``metric-ff``), ``seed``, ``substep_timeout`` (control
    steps before a sub-step counts as failed, at most: models that record how long the
    demonstrations of each sub-step took get TIMEOUT_FACTOR times the longest, see
    :func:`substep_timeouts`), ``max_recoveries`` (replans and retries per
    episode before it gives up), ``median_window`` (frames in each block's position median),
    ``occlusion_radius`` (metres: a block the agent does not hold keeps its estimate while the
    grip site is this close to it; 0 turns it off).
    """

    privileged = False
    cameras: tuple[str, ...] = ("agentview_image", "wrist_image")
    planner_guided = False
    label = "nsm"

    def __init__(self, model: str | None = None, planner: str = "auto", seed: int = 0,
                 substep_timeout: int = 200, max_recoveries: int = 10, median_window: int = 5,
                 occlusion_radius: float = OCCLUSION_RADIUS):
        from nsm_agent.skills.library import SkillExecutor

        for name, value, low in (("seed", seed, 0), ("substep_timeout", substep_timeout, 1),
                                 ("max_recoveries", max_recoveries, 0), ("median_window", median_window, 1)):
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"nsm agent: {name} must be an integer >= {low}, got {value!r}")
        if isinstance(occlusion_radius, bool) or not isinstance(occlusion_radius, int | float) or \
                not 0.0 <= occlusion_radius <= 0.5:
            raise ValueError(f"nsm agent: occlusion_radius must be a number of metres in [0, 0.5], got {occlusion_radius!r}")
        self.median_window = median_window
        self.occlusion_radius = float(occlusion_radius)
        import torch

        torch.set_num_threads(1)  # batch-1 inference: more threads only add synchronisation
        self.model = NSMModel.load(model)
        self.planner = planner
        self.seed = seed
        self.substep_timeout = substep_timeout
        self.timeouts = substep_timeouts(self.model.skills.summary, substep_timeout)
        self.max_recoveries = max_recoveries
        self.executor = SkillExecutor(self.model.skills, seed)
        self.table_z = float(np.mean([a["position"][2] for a in self.model.areas.values()]))
        # the learned agentview camera's (-x here: the camera faces the robot across the table)
        self.viewing_direction = horizontal_viewing_direction(self.model.perception.prior.projection)
        self._record: dict[str, Any] = {}

    @staticmethod
    def availability(model: str | None = None) -> str | None:
        try:
            import diffusers  # noqa: F401
            import safetensors  # noqa: F401
            import torch  # noqa: F401
        except ImportError as err:
            return f"the NSM skills need torch, diffusers and safetensors: pip install 'nsm-agent[skills]' ({err})"
        try:
            read_manifest(resolve_model_dir(model))
        except ModelError as err:
            return f"{err} (or pass --agent-opt model=DIR, or set NSM_AGENT_MODEL)"
        return None

    # -- episode ---------------------------------------------------------------------------
    def reset(self, observation: Mapping[str, np.ndarray], info: Mapping[str, Any]) -> None:
        self.blocks = {int(b["id"]): b for b in info["blocks"]}
        self.half = {b: float(spec["half_size"]) for b, spec in self.blocks.items()}
        self.positions: dict[int, np.ndarray] = {}
        self._estimates: dict[int, list[np.ndarray]] = {}
        self._grip_offset: np.ndarray | None = None  # held block centre minus grip site
        self._anchors: dict[int, np.ndarray] = {}  # blocks put down, or under a lifted one: kept there
        self._handled: set[int] = set()  # blocks the agent has had in its fingers
        self._misses: dict[int, int] = {}  # grasps of a block in a row that did not hold it
        self._contact: tuple[np.ndarray, list[int]] | None = None  # aim shift, supports moved by it
        self._aim_shift = np.zeros(3)  # where the reach and grasp aim off the moved block's estimate
        self._doubts: dict[int, int] = {}  # frames in a row seen far from there
        self._motion: list[np.ndarray] = []  # grip site and aperture in the current sub-step
        self._motion_started = -1  # agent step at which that sub-step started
        self.t = 0
        self.recoveries = 0
        self._retreat_reason: str | None = None
        self._reperceive: dict[str, Any] | None = None
        self._nearest = False  # the plan came from the nearest configuration (see _replan)
        self._replacing = False  # the running operator puts a stray block back (STRAY_RADIUS_M)
        self.executor.reseed(self.seed * 1_000_003 + int(info.get("episode_seed", 0)))
        self._record = {"plans": [], "events": []}
        self.moved: int | None = None
        goal_poses = configuration_poses(info["goal"], self.half, self.model.areas)
        self.goal_facts = self.model.domain.ground_goal(goal_poses)
        self._perceive(observation, require_all=True)
        self.done = False
        self._replan("start")

    def episode_record(self) -> dict[str, Any]:
        """The plans (with the step and reason of each replan) and recovery events of the episode."""
        return self._record

    def act(self, observation: Mapping[str, np.ndarray]) -> np.ndarray:
        self.t += 1
        self._perceive(observation)
        if self.done:
            return HOLD.copy()
        if self._reperceive is not None:
            return self._hold_and_reperceive(observation)
        if self._retreat_reason is not None:
            return self._back_off(observation)
        features = self._features(observation["state"])
        action = None if self._stalled(observation["state"], features) else self.executor.step(features)
        while action is None:  # the sub-step's termination fired: hand over
            self._advance(observation)
            if self.done or self._reperceive is not None:
                return HOLD.copy()
            if self._retreat_reason is not None:
                return self._back_off(observation)
            action = self.executor.step(self._features(observation["state"]))
        timeout = self.timeouts[self.executor.substep]
        if self.executor.steps > timeout:
            self._recover(observation, f"{self.executor.substep} did not terminate in {timeout} steps")
            return HOLD.copy()
        empty = self._empty_grasp(observation["state"])
        if empty is not None:
            self._recover(observation, empty)
            return HOLD.copy()
        return action

    # -- perception and symbols ------------------------------------------------------------------
    def _perceive(self, obs: Mapping[str, np.ndarray], require_all: bool = False) -> None:
        """Update block positions: the per-axis median of the last few estimates of each block.

        A block at rest does not move, and single frames can be wrong where the gripper
        hides a block from one camera; the median of a short window drops such outliers
        at a lag of a couple of frames. A block not in the fingers keeps its estimate while
        the grip site is within ``occlusion_radius`` of it: there the fingers hide it from
        both cameras and the estimates drift (32 mm in a traced grasp as the fingers
        closed), while a block nobody holds stays where it was seen. A block in the fingers
        follows the grip site: from the frame the fingers close on it (proprioception: the
        aperture within HOLD_MARGIN of its width) its position is the grip site plus the
        offset to the estimate kept from before the hand came close, until they open. The
        camera estimate of a held block is worse: lifted higher than any demonstration
        lifted one (over a 3-high stack) it drifted 17 cm from the hand in a traced 4-block
        game (the regression trees cannot extrapolate), and the grasp never terminated.
        A block the agent let go of stays where it let go (see PLACED_TRUST_M), and the
        blocks beneath one the fingers close on stay where they were seen (SUPPORT_RADIUS_M),
        until the cameras consistently see them elsewhere, or a recovery or re-perception
        doubts them.
        Blocks the agent has never held sit as the environment stacked them, centred on
        each other: each such stack takes its median xy (:func:`~nsm_agent.world.align_stacks`).
        Over 30 4-block tower starts this took the top block's error from a median of
        4.6 mm / max 34.3 mm to 3.5 / 13.9. Blocks the agent has held keep their own
        estimates and do not vote (where the agent put one down is its own evidence).
        """
        seen = self.model.perception.perceive(obs["agentview_image"], obs["wrist_image"], obs["state"],
                                              self.blocks.values())
        eef = np.asarray(obs["state"][:3], dtype=np.float64)
        held = None
        if self._moved_may_be_held() and self.moved in self.positions and self._fingers_on_moved(obs["state"]):
            held = self.moved
            if self._grip_offset is None:  # the estimate kept from before the hand came close
                shift, self._aim_shift = self._aim_shift, np.zeros(3)
                self._contact = (shift, self._anchor_supports(held, shift))
                self.positions[held] = self.positions[held] + shift
                self._grip_offset = self.positions[held] - eef
            self.positions[held] = eef + self._grip_offset
            self._estimates[held] = [self.positions[held]]
            self._anchors.pop(held, None)
            self._handled.add(held)
        else:
            if self._grip_offset is not None and self.executor.substep == "release":
                # let go of it here: it comes to rest on its support (released a few mm above it)
                self._anchors[self.moved] = np.r_[self.positions[self.moved][:2],
                                                 self._onto_top()[2] + self.half[self.moved]]
                self.positions[self.moved] = self._anchors[self.moved].copy()
                self._doubts[self.moved] = 0
            self._grip_offset = None
        for b, p in seen.items():
            if b == held:
                continue
            near = b in self.positions and np.linalg.norm(self.positions[b] - eef) < self.occlusion_radius
            if p.found and not near:
                window = self._estimates.setdefault(b, [])
                window.append(np.asarray(p.position, dtype=np.float64))
                del window[:-self.median_window]
                estimate = np.median(np.array(window), axis=0)
                if b in self._anchors:
                    far = np.linalg.norm(estimate - self._anchors[b]) >= PLACED_TRUST_M
                    self._doubts[b] = self._doubts[b] + 1 if far else 0
                    if self._doubts[b] < PLACED_DOUBT_FRAMES:
                        continue
                    del self._anchors[b]
                self.positions[b] = estimate
        untouched = [b for b in self.positions if b not in self._handled]
        self.positions = align_stacks(self.positions, self.half, untouched)
        if require_all:
            lost = [b for b in self.blocks if b not in self.positions]
            if lost:
                names = ", ".join(f"block {b} ({self.blocks[b]['colour']})" for b in lost)
                raise PerceptionError(f"perception cannot find {names} in either camera")

    def _anchor_supports(self, lifted: int, shift: np.ndarray) -> list[int]:
        """Keep the blocks under ``lifted`` where they are now (see SUPPORT_RADIUS_M), moved by
        ``shift`` (the aim that found ``lifted`` off its estimate: see GRASP_SEARCH); returns them."""
        top = self.positions[lifted]
        supports = [b for b, p in self.positions.items()
                    if b != lifted and p[2] < top[2] and np.linalg.norm(p[:2] - top[:2]) < SUPPORT_RADIUS_M]
        for b in supports:
            self._anchors[b] = self.positions[b] + shift
            self.positions[b] = self._anchors[b].copy()
            self._doubts[b] = 0
        return supports

    def _moved_may_be_held(self) -> bool:
        """Whether the moved block may be in the hand (from the grasp on; the grasp sub-step lifts it)."""
        return self._retreat_reason is None and self.executor.substep in ("grasp", "reach_place", "release")

    def _poses(self) -> dict[str, dict[str, Any]]:
        return object_poses(self.positions, self.half, self.model.areas)

    def _problem(self, nearest: bool = False) -> str:
        """The planning problem from the perceived poses, or (``nearest``) from the configuration
        nearest to them (:func:`~nsm_agent.world.nearest_configuration`)."""
        if nearest:
            poses = configuration_poses(nearest_configuration(self.positions, self.half, self.model.areas),
                                        self.half, self.model.areas)
        else:
            poses = self._poses()
        return self.model.domain.make_problem(self.model.domain.ground_state(poses), self.goal_facts, sorted(poses))

    def _replan(self, reason: str, tries: int = 0) -> None:
        """Plan from the perceived state; mid-episode, a failure first re-perceives (:meth:`_hold_and_reperceive`)."""
        from nsm_agent.symbolic.planners import PlannerError

        if reason != "start" and self._replace_stray_block():
            return
        nearest = False
        try:
            plan = self.model.domain.plan(self._problem(), planner=self.planner)
            self._nearest = False
        except PlannerError as err:
            if reason != "start" and tries < REPERCEIVE_TRIES:
                self._event("reperceive", f"no plan from the perceived state ({err}); holding still to look again")
                self._estimates.clear()
                self._anchors.clear()
                self._reperceive = {"reason": reason, "tries": tries + 1, "steps": 0}
                return
            plan = self._plan_from_nearest_configuration(reason, err)
            nearest = True
        self.plan = list(plan.steps)
        self.step_index = 0
        self._record["plans"].append({"step": self.t, "reason": reason, "planner": plan.planner,
                                      "plan": [str(s) for s in self.plan],
                                      **({"grounding": "nearest configuration"} if nearest else {})})
        if not self.plan:
            self.done = True
            return
        self._start_operator()

    def _replace_stray_block(self) -> bool:
        """Start putting a block that is off what it stands on back onto it (see STRAY_RADIUS_M)."""
        config = nearest_configuration(self.positions, self.half, self.model.areas)
        for area, stack in config.items():
            if not stack:
                continue
            b = stack[-1]  # only the top of a stack can be lifted straight off
            if b in self._anchors or len(self._estimates.get(b, ())) < self.median_window:
                continue  # where it was put down or an estimate not yet refreshed: not evidence enough
            support = block_name(stack[-2]) if len(stack) > 1 else area
            centre = self.positions[stack[-2]][:2] if len(stack) > 1 else np.asarray(self.model.areas[area]["position"][:2])
            off = float(np.linalg.norm(self.positions[b][:2] - centre))
            if off <= STRAY_RADIUS_M:
                continue
            self._event("re-place", f"{block_name(b)} is {100 * off:.1f} cm off {support} (the {area} area's "
                                    f"stack in the nearest configuration): putting it back onto it")
            self.recoveries += 1  # bounded like the recoveries: a block that keeps landing off ends the episode
            if self.recoveries > self.max_recoveries:
                raise AgentFailure(f"gave up after {self.max_recoveries} recoveries; last: {block_name(b)} off {support}")
            self._replacing = True
            self.moved, self.onto = b, support
            self._start_reach()
            return True
        return False

    def _plan_from_nearest_configuration(self, reason: str, err: Exception):
        """The last resort when the perceived poses ground to a state with no plan.

        A block the demonstrations never showed where it is (traced, 5-block seed 8: dropped
        on the table 11 cm from the middle area's centre, 9 cm from the left's after a grasp
        timed out) can ground to no support at all; every perceived scene has a nearest
        configuration, and the skills still act on the perceived positions. Until a plan
        from the perceived poses is found again, the rest of the plan is checked against
        that configuration too (:meth:`_rest_of_plan_valid`).
        """
        from nsm_agent.symbolic.planners import PlannerError

        try:
            plan = self.model.domain.plan(self._problem(nearest=True), planner=self.planner)
        except PlannerError as nearest_err:
            raise AgentFailure(f"planning from the perceived state failed ({reason}): {err}; "
                               f"from the nearest configuration: {nearest_err}") from err
        config = nearest_configuration(self.positions, self.half, self.model.areas)
        self._event("nearest-configuration", f"no plan from the perceived poses ({err}); planned from the nearest "
                                             f"configuration {config}")
        self._nearest = True
        return plan

    def _start_operator(self) -> None:
        roles = self.model.domain.step_objects(self.plan[self.step_index])
        if roles.moved is None or roles.onto is None:
            raise AgentFailure(f"the learned action {roles.action} has no moved/onto roles to execute")
        self.moved = int(roles.moved.removeprefix("block"))
        self.onto = roles.onto
        self._start_reach()

    def _start_reach(self) -> None:
        """Start the reach-pick of the moved block, aimed where the grasp search says (GRASP_SEARCH)."""
        tries = self._misses.get(self.moved, 0)
        step = GRASP_SEARCH[tries % len(GRASP_SEARCH)] * self.half[self.moved]
        self._aim_shift = np.r_[step * self.viewing_direction, 0.0]
        if step:
            self._event("grasp-search", f"{block_name(self.moved)} missed {tries} time(s) in a row at its estimate: "
                                        f"aiming {1000 * step:+.0f} mm along the agentview viewing direction")
        self.executor.start(SUBSTEPS[0])

    def _onto_top(self) -> np.ndarray:
        """Top centre of what the moved block goes onto (an area's surface or a block's top face)."""
        if self.onto in self.model.areas:
            return np.asarray(top_of(self.onto, self.model.areas), dtype=np.float64)
        b = int(self.onto.removeprefix("block"))
        return self.positions[b] + np.array([0.0, 0.0, self.half[b]])

    def _features(self, state: np.ndarray) -> np.ndarray:
        moved = self.positions[self.moved]
        if self._grip_offset is None and self.executor.substep in ("reach_pick", "grasp"):
            moved = moved + self._aim_shift
        onto_top = self._onto_top()
        others = [self.positions[b][2] + self.half[b] for b in self.positions if b != self.moved]
        return skill_features(np.asarray(state, dtype=np.float64), moved, self.half[self.moved], onto_top, others,
                              self.table_z)

    def _hold_and_reperceive(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """Hold still (gripper open) while fresh estimates fill the median windows, then replan."""
        state = self._reperceive
        state["steps"] += 1
        if state["steps"] <= REPERCEIVE_STEPS:
            return HOLD.copy()
        self._reperceive = None
        self._replan(state["reason"], tries=state["tries"])
        if self.done or self._reperceive is not None:
            return HOLD.copy()
        action = self.executor.step(self._features(obs["state"]))
        return HOLD.copy() if action is None else action

    def _event(self, kind: str, detail: str) -> None:
        self._record["events"].append({"step": self.t, "event": kind, "detail": detail})

    # -- hand-over between sub-steps -------------------------------------------------------------
    def _back_off(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """Recovery: open and rise straight up to the demonstrations' start heights, hold there
        until every block's estimate is fresh (:meth:`_windows_full`, at most REPERCEIVE_STEPS
        more steps), then replan.

        A fixed motion, not a learned skill: after a failed sub-step the arm can be anywhere
        (fingers on a block, below a stack top), where no demonstration starts.
        """
        self._retreat_steps += 1
        dz = self.table_z + BACK_OFF_HEIGHT - float(obs["state"][2])
        risen = dz <= 0.01 or self._retreat_steps > BACK_OFF_STEPS
        if risen and (self._windows_full() or self._retreat_steps > BACK_OFF_STEPS + REPERCEIVE_STEPS):
            why, self._retreat_reason = self._retreat_reason, None
            self._replan(why)
            if self.done or self._reperceive is not None:
                return HOLD.copy()
            action = self.executor.step(self._features(obs["state"]))
            return HOLD.copy() if action is None else action
        action = HOLD.copy()
        if not risen:
            action[2] = np.clip(12.0 * dz, 0.0, 0.6)
        return action

    def _windows_full(self) -> bool:
        """Whether every block not kept where it was put has a full median window of fresh estimates.

        After a recovery the moved block's window holds only where the hand last had it:
        a stray check on that (:meth:`_replace_stray_block`) skips it, and the plan goes on
        without it. Traced (5-block seed 8): block 4, dragged 10 cm by a grasp that timed
        out, was re-placed only one operator later.
        """
        return all(b in self._anchors or len(self._estimates.get(b, ())) >= self.median_window for b in self.blocks)

    def _advance(self, obs: Mapping[str, np.ndarray]) -> None:
        current = self.executor.substep
        if current == "grasp" and not self._holding(obs):
            self._recover(obs, f"grasp of {block_name(self.moved)} failed: it is not in the gripper")
            return
        if current == "grasp":  # it holds: the search for this block is over (see GRASP_SEARCH)
            self._misses.pop(self.moved, None)
            self._contact = None
        if current != SUBSTEPS[-1]:
            self.executor.start(SUBSTEPS[SUBSTEPS.index(current) + 1])
            return
        if self._replacing:
            self._replacing = False
            self._replan(f"put {block_name(self.moved)} back onto {self.onto}")
            return
        self.step_index += 1
        if not self._rest_of_plan_valid():
            self._event("replan", "the perceived state left the plan")
            self._replan("the perceived state left the plan")
        elif self.step_index >= len(self.plan):
            self.done = True
        else:
            self._start_operator()

    def _empty_grasp(self, state: np.ndarray) -> str | None:
        """Why the grasp missed, when proprioception says so (the fingers closed well past the
        block's width while grasping or carrying it), else None."""
        if self.executor.substep not in ("grasp", "reach_place"):
            return None
        aperture, width = float(state[6] - state[7]), 2 * self.half[self.moved]
        if aperture >= width - EMPTY_GRASP_MARGIN:
            return None
        return (f"grasp of {block_name(self.moved)} failed: the fingers closed to {1000 * aperture:.0f} mm, "
                f"the block is {1000 * width:.0f} mm wide")

    def _stalled(self, state: np.ndarray, features: np.ndarray) -> bool:
        """Whether the running sub-step stood still (see STALL_STEPS) with its termination likely."""
        started = self.t - self.executor.steps
        if started != self._motion_started:
            self._motion_started, self._motion = started, []
        self._motion.append(np.r_[np.asarray(state[:3], dtype=np.float64), float(state[6] - state[7])])
        del self._motion[:-STALL_STEPS]
        window, where = STALL_STEPS, ""
        if self.executor.substep == "reach_pick":
            off = float(np.linalg.norm(np.asarray(state[:3], dtype=np.float64)
                                       - (self.positions[self.moved] + self._aim_shift)))
            window = REACH_ARRIVED_STALL_STEPS if off < REACH_ARRIVED_M else STALL_STEPS
            where = f", {1000 * off:.0f} mm from its aim"
        motion = self._motion[-window:]
        if len(motion) < window or np.ptp(np.array(motion), axis=0).max() >= STALL_MOTION_M:
            return False
        p = self.executor.done_probability(features)
        if p < STALL_DONE_PROBABILITY[self.executor.substep]:
            return False
        self._event("stall", f"{self.executor.substep} stood still {window} steps{where} with its termination "
                             f"at {p:.2f}: handed over")
        return True

    def _fingers_on_moved(self, state: np.ndarray) -> bool:
        """Whether the fingers are closed on something the moved block's width (proprioception)."""
        aperture, width = float(state[6] - state[7]), 2 * self.half[self.moved]
        return width - EMPTY_GRASP_MARGIN <= aperture <= width + HOLD_MARGIN

    def _holding(self, obs: Mapping[str, np.ndarray]) -> bool:
        """Whether the grasp ended with the moved block in the fingers: closed to its width.

        The fingers stop on a block between them; closed on nothing, or after the block
        slipped out, they close to about 1 mm. (The camera estimate of a lifted block is
        no judge: see :meth:`_perceive`.)
        """
        return self._fingers_on_moved(obs["state"])

    def _rest_of_plan_valid(self) -> bool:
        from nsm_agent.symbolic.planners import InvalidPlanError
        from nsm_agent.symbolic.planners.validate import validate_plan

        for nearest in (False, True) if self._nearest else (False,):
            try:
                validate_plan(self.model.domain.domain_pddl, self._problem(nearest), self.plan[self.step_index:])
            except InvalidPlanError:
                continue
            return True
        return False

    def _recover(self, obs: Mapping[str, np.ndarray], why: str) -> None:
        """A failed sub-step: back off (open, rise; :meth:`_back_off`), then replan from what is seen."""
        self._event("recover", why)
        if why.startswith("grasp of"):  # the fingers closed on less than the block (see GRASP_SEARCH)
            self._misses[self.moved] = self._misses.get(self.moved, 0) + 1
            if self._contact is not None and self._contact[0].any():  # a wrong aim moved the supports
                shift, supports = self._contact
                for b in supports:
                    if b in self._anchors:
                        self._anchors[b] = self._anchors[b] - shift
                        self.positions[b] = self._anchors[b].copy()
        self._contact = None
        self._aim_shift = np.zeros(3)
        self._anchors.pop(self.moved, None)  # the failed sub-step may have moved it: look again
        self._replacing = False  # a re-place that failed is looked at again at the replan
        self.recoveries += 1
        if self.recoveries > self.max_recoveries:
            raise AgentFailure(f"gave up after {self.max_recoveries} recoveries; last: {why}")
        self._retreat_reason = why
        self._retreat_steps = 0
