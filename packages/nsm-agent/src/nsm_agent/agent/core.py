"""The NSM agent: the parts of :mod:`nsm_agent.agent` wired into the harness's agent protocol
(what happens between sub-steps and operators is in :mod:`nsm_agent.agent.flow`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from nsm_agent.agent.config import ConfigError, NSMAgentConfig
from nsm_agent.agent.executor import OperatorExecutor, demonstrated_lengths, substep_timeouts
from nsm_agent.agent.flow import PlanFlow
from nsm_agent.agent.grasp_search import GraspSearch, horizontal_viewing_direction
from nsm_agent.agent.planning import PlanFinder
from nsm_agent.agent.provenance import model_digest, runtime_limits
from nsm_agent.agent.recovery import HOLD, Mode, Recovery
from nsm_agent.agent.tracker import BlockTracker
from nsm_agent.model import ModelError, NSMModel, read_manifest, resolve_model_dir
from nsm_agent.skills.features import skill_features
from nsm_agent.world import top_of

__all__ = ["NSMAgent"]


class NSMAgent(PlanFlow):
    """Learned PDDL domain + planner + perception + diffusion skills.

    At reset it perceives every block of the task, grounds the start and the goal with the
    learned domain's predicates, and plans; each plan step runs as four diffusion
    sub-policies (:mod:`~nsm_agent.agent.executor`). A failed sub-step backs off and replans
    (:mod:`~nsm_agent.agent.recovery`); after each operator the rest of the plan is checked
    against what is seen (:mod:`~nsm_agent.agent.planning`). It sees what a VLA sees: both
    images, ``state`` and the reset info's task (``blocks``, ``goal``), never privileged poses.

    Options: ``model`` (a model directory, default ``$NSM_AGENT_MODEL`` or the shipped one; or a
    loaded :class:`~nsm_agent.model.NSMModel`),
    ``config`` (an :class:`NSMAgentConfig`) and any field of it by its dotted name
    (``recovery.max_recoveries=0``; ``hanoi-bench run --agent nsm --agent-opt KEY=VALUE``).
    """

    privileged = False
    cameras: tuple[str, ...] = ("agentview_image", "wrist_image")
    planner_guided = False
    label = "nsm"

    def __init__(self, model: str | NSMModel | None = None, config: NSMAgentConfig | None = None, **options: Any):
        from nsm_agent.skills.library import SkillExecutor

        if config is not None and options:
            raise ConfigError("nsm agent: pass either config or options by their dotted keys, not both")
        self.config = config if config is not None else NSMAgentConfig.from_options(options)
        import torch

        torch.set_num_threads(1)  # batch-1 inference: more threads only add synchronisation
        self.model = model if isinstance(model, NSMModel) else NSMModel.load(model)
        limits = runtime_limits(self.model.manifest, demonstrated_lengths(self.model.skills.summary))
        explicit = config is not None or "recovery.back_off_height_m" in options
        self.config = limits.fit(self.config, explicit=explicit)
        self.model_digest = model_digest(self.model.directory)
        h = self.config.handover
        skills = SkillExecutor(self.model.skills, self.config.seed, threshold=h.termination_threshold,
                               confirm=h.termination_confirm)
        self.executor = OperatorExecutor(skills, h, self.config.tracking,
                                         substep_timeouts(limits.substep_frames_max, self.config.timeouts))
        self.table_z = float(np.mean([a["position"][2] for a in self.model.areas.values()]))
        # the learned agentview camera's (-x here: the camera faces the robot across the table)
        self.viewing_direction = horizontal_viewing_direction(self.model.perception.prior.projection)
        self._record: dict[str, Any] = {}

    @property
    def agent_config(self) -> dict[str, Any]:
        """The effective configuration, as JSON (the harness records it in the results header)."""
        return self.config.to_dict()

    @property
    def timeouts(self) -> dict[str, int]:
        """Each sub-step's timeout in control steps."""
        return dict(self.executor.timeouts)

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
        blocks = {int(b["id"]): b for b in info["blocks"]}
        self.tracker = BlockTracker(self.config.tracking, self.model.perception, blocks)
        self.half = self.tracker.half
        self.recovery = Recovery(self.config.recovery)
        self.grasp_search = GraspSearch(self.config.grasp_search, self.viewing_direction)
        self.t = 0
        self.nearest = False  # the plan came from the nearest configuration
        self.replacing = False  # the running operator puts a stray block back
        self.executor.reset(self.config.seed * 1_000_003 + int(info.get("episode_seed", 0)))
        self._record = {"plans": [], "events": []}
        self.moved: int | None = None
        self.onto: str | None = None
        self.planner = PlanFinder(self.model.domain, self.model.areas, self.half, info["goal"], self.config.planning)
        self._perceive(observation)
        self.tracker.require_all()
        self.replan("start")

    @property
    def blocks(self) -> dict[int, Mapping[str, Any]]:
        return self.tracker.blocks

    @property
    def positions(self) -> dict[int, np.ndarray]:
        """Where the agent believes each block is (block id -> centre, metres)."""
        return self.tracker.positions

    @property
    def done(self) -> bool:
        return self.recovery.mode is Mode.DONE

    @property
    def mode(self) -> Mode:
        return self.recovery.mode

    @property
    def recoveries(self) -> int:
        return self.recovery.recoveries

    def episode_record(self) -> dict[str, Any]:
        """The plans (with the step and reason of each replan) and recovery events of the episode."""
        return self._record

    def act(self, observation: Mapping[str, np.ndarray]) -> np.ndarray:
        self.t += 1
        self._perceive(observation)
        mode = self.recovery.mode
        if mode is Mode.DONE:
            return HOLD.copy()
        if mode is Mode.REPERCEIVE:
            return self._hold_to_look(observation)
        if mode is Mode.BACK_OFF:
            return self._back_off(observation)
        features = self.features(observation["state"])
        stall = self.executor.stall(self.t, observation["state"], features, self._reach_aim())
        if stall is not None:
            self._event("stall", stall)
        action = None if stall is not None else self.executor.step(features)
        while True:
            while action is None:  # the sub-step's termination fired: hand over
                self._advance(observation)
                if self.recovery.mode in (Mode.DONE, Mode.REPERCEIVE):
                    return HOLD.copy()
                if self.recovery.mode is Mode.BACK_OFF:
                    return self._back_off(observation)
                action = self.executor.step(self.features(observation["state"]))
            failure = self.executor.timed_out() or (self._checks_grasps and self.executor.empty_grasp(
                observation["state"], self.moved, self.half[self.moved])) or None
            if failure is None:
                return action
            if self.config.recovery.back_off:
                self.recover(failure)
                return HOLD.copy()
            self._event("timeout", f"{failure.reason}: handed over (recovery is off)")
            action = None

    @property
    def _checks_grasps(self) -> bool:
        """Whether proprioception's verdict on a grasp is acted on (only a recovery can act on it)."""
        return self.config.recovery.back_off and self.config.handover.aperture_check

    # -- perception and skill inputs ---------------------------------------------------------------
    def _perceive(self, obs: Mapping[str, np.ndarray]) -> None:
        may_hold = self.recovery.mode is not Mode.BACK_OFF and self.executor.substep in ("grasp", "reach_place",
                                                                                         "release")
        contact = self.tracker.update(obs, moved=self.moved, may_hold=may_hold,
                                      releasing=self.executor.substep == "release",
                                      aim_shift=self.grasp_search.shift, onto_top=self._onto_top)
        if contact is not None:
            self.grasp_search.touched(contact)

    def _onto_top(self) -> np.ndarray:
        """Top centre of what the moved block goes onto (an area's surface or a block's top face)."""
        if self.onto in self.model.areas:
            return np.asarray(top_of(self.onto, self.model.areas), dtype=np.float64)
        b = int(self.onto.removeprefix("block"))
        return self.positions[b] + np.array([0.0, 0.0, self.half[b]])

    def _reach_aim(self) -> np.ndarray | None:
        return self.positions[self.moved] + self.grasp_search.shift if self.executor.substep == "reach_pick" else None

    def features(self, state: np.ndarray) -> np.ndarray:
        """The running sub-policy's input: the moved block (at the grasp search's aim until it is
        held), what it goes onto and the other blocks' heights, relative to the hand."""
        moved = self.positions[self.moved]
        if not self.tracker.holding and self.executor.substep in ("reach_pick", "grasp"):
            moved = moved + self.grasp_search.shift
        onto_top = self._onto_top()
        others = [self.positions[b][2] + self.half[b] for b in self.positions if b != self.moved]
        return skill_features(np.asarray(state, dtype=np.float64), moved, self.half[self.moved], onto_top, others,
                              self.table_z)

    def _event(self, kind: str, detail: str) -> None:
        self._record["events"].append({"step": self.t, "event": kind, "detail": detail})
