"""One operator's four sub-policies, and the checks that end a sub-step early.

Each plan step is executed as reach-pick, grasp, reach-place and release, diffusion
sub-policies whose learned terminations hand over to the next
(:class:`~nsm_agent.skills.library.SkillExecutor`). Around them: a sub-step that stands
still with its termination likely hands over (a stall); one that runs past its timeout,
or whose fingers close well past the moved block's width, has failed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from nsm_agent.agent.config import HandoverConfig, TimeoutConfig, TrackingConfig
from nsm_agent.agent.failures import Failure, FailureKind
from nsm_agent.skills.demonstrations import SUBSTEPS
from nsm_agent.world import block_name

__all__ = ["OperatorExecutor", "Skills", "substep_timeouts"]


class Skills(Protocol):
    """What the executor needs of :class:`~nsm_agent.skills.library.SkillExecutor`."""

    substep: str | None
    steps: int

    def start(self, substep: str) -> None: ...

    def step(self, features: np.ndarray) -> np.ndarray | None: ...

    def done_probability(self, features: np.ndarray) -> float: ...

    def reseed(self, seed: int) -> None: ...


def substep_timeouts(frames_max: Mapping[str, int | None], config: TimeoutConfig) -> dict[str, int]:
    """Each sub-step's timeout from its demonstrations' longest run (``config.cap`` where unknown)."""
    timeouts = {}
    for substep in SUBSTEPS:
        longest = frames_max.get(substep)
        timeouts[substep] = config.cap if longest is None else \
            min(config.cap, max(config.floor, math.ceil(config.factor * longest)))
    return timeouts


def demonstrated_lengths(skills_summary: Mapping[str, Any]) -> dict[str, int | None]:
    """``frames_max`` per sub-step from a skills training summary (None where not recorded)."""
    per_substep = skills_summary.get("per_substep", {})
    return {s: per_substep.get(s, {}).get("frames_max") for s in SUBSTEPS}


class OperatorExecutor:
    """Runs the sub-steps of the current operator and watches them (see the module docstring)."""

    def __init__(self, skills: Skills, handover: HandoverConfig, tracking: TrackingConfig,
                 timeouts: Mapping[str, int]):
        self.skills = skills
        self.handover = handover
        self.tracking = tracking
        self.timeouts = dict(timeouts)
        self._motion: list[np.ndarray] = []  # grip site and aperture in the current sub-step
        self._motion_started = -1  # agent step at which that sub-step started

    @property
    def substep(self) -> str | None:
        return self.skills.substep

    @property
    def steps(self) -> int:
        return self.skills.steps

    def reset(self, seed: int) -> None:
        self.skills.reseed(seed)
        self._motion, self._motion_started = [], -1

    def start(self, substep: str) -> None:
        self.skills.start(substep)

    def start_next(self) -> bool:
        """Start the sub-step after the current one; False after the release (the operator is done)."""
        if self.substep == SUBSTEPS[-1]:
            return False
        self.skills.start(SUBSTEPS[SUBSTEPS.index(self.substep) + 1])
        return True

    def step(self, features: np.ndarray) -> np.ndarray | None:
        """The sub-policy's next action, or None when its termination fires."""
        return self.skills.step(features)

    def done_probability(self, features: np.ndarray) -> float:
        return self.skills.done_probability(features)

    def stall(self, t: int, state: np.ndarray, features: np.ndarray, aim: np.ndarray | None) -> str | None:
        """Why the running sub-step hands over as stalled (stood still with its termination
        likely), else None. ``t`` is the agent's step, ``aim`` where a reach-pick aims."""
        if not self.handover.stall:
            return None
        h = self.handover
        started = t - self.skills.steps
        if started != self._motion_started:
            self._motion_started, self._motion = started, []
        self._motion.append(np.r_[np.asarray(state[:3], dtype=np.float64), float(state[6] - state[7])])
        del self._motion[:-h.stall_steps]
        window, where = h.stall_steps, ""
        if self.substep == "reach_pick" and aim is not None:
            off = float(np.linalg.norm(np.asarray(state[:3], dtype=np.float64) - aim))
            window = h.reach_arrived_stall_steps if off < h.reach_arrived_m else h.stall_steps
            where = f", {1000 * off:.0f} mm from its aim"
        motion = self._motion[-window:]
        if len(motion) < window or np.ptp(np.array(motion), axis=0).max() >= h.stall_motion_m:
            return None
        p = self.skills.done_probability(features)
        if p < getattr(h.stall_done_probability, self.substep):
            return None
        return f"{self.substep} stood still {window} steps{where} with its termination at {p:.2f}: handed over"

    def timed_out(self) -> Failure | None:
        """A failure when the running sub-step ran past its timeout."""
        timeout = self.timeouts[self.substep]
        if self.skills.steps > timeout:
            return Failure(FailureKind.TIMEOUT, f"{self.substep} did not terminate in {timeout} steps")
        return None

    def empty_grasp(self, state: np.ndarray, moved: int, half_size: float) -> Failure | None:
        """A failure when proprioception says the grasp missed: the fingers closed well past the
        block's width while grasping or carrying it."""
        if self.substep not in ("grasp", "reach_place"):
            return None
        aperture, width = float(state[6] - state[7]), 2 * half_size
        if aperture >= width - self.tracking.empty_grasp_margin_m:
            return None
        return Failure(FailureKind.EMPTY_GRASP, f"grasp of {block_name(moved)} failed: the fingers closed to "
                                                f"{1000 * aperture:.0f} mm, the block is {1000 * width:.0f} mm wide")
