"""The groups of the NSM agent's configuration, one per concern, each validated when made.

A bad value names its dotted key and its valid range (:class:`ConfigError`). The defaults
are the shipped agent's; :class:`nsm_agent.agent.config.NSMAgentConfig` nests one of each.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

__all__ = ["PLANNERS", "ConfigError", "GraspSearchConfig", "HandoverConfig", "PlanningConfig", "RecoveryConfig",
           "SubstepProbabilities", "TimeoutConfig", "TrackingConfig", "check_number"]

PLANNERS = ("auto", "fast-downward", "pyperplan", "metric-ff")


class ConfigError(ValueError):
    """An unknown configuration key, or a value outside its valid range."""


def check_number(where: str, value: Any, low: float, high: float = math.inf, integer: bool = False) -> None:
    kind = int if integer else (int, float)
    if isinstance(value, bool) or not isinstance(value, kind) or not low <= value <= high:
        what = "an integer" if integer else "a number"
        span = f">= {low}" if high == math.inf else f"in [{low}, {high}]"
        raise ConfigError(f"nsm agent: {where} must be {what} {span}, got {value!r}")


def _flag(where: str, value: Any) -> None:
    if not isinstance(value, bool):
        raise ConfigError(f"nsm agent: {where} must be true or false, got {value!r}")


class _Group:
    """Validation shared by the nested groups: ``_ranges`` maps a field to (low, high, integer)."""

    prefix: ClassVar[str] = ""
    _ranges: ClassVar[dict[str, tuple[float, float, bool]]] = {}

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            value, where = getattr(self, f.name), f"{self.prefix}.{f.name}"
            if f.name in self._ranges:
                low, high, integer = self._ranges[f.name]
                check_number(where, value, low, high, integer)
            elif f.type in ("bool", bool):
                _flag(where, value)


@dataclass(frozen=True)
class TrackingConfig(_Group):
    """Block estimates from perception (:mod:`nsm_agent.agent.tracker`).

    A block's position is the per-axis median of its last ``median_window`` estimates (1: the
    latest alone). A block the agent does not hold keeps its estimate while the grip site is
    within ``occlusion_radius_m`` (0 turns this off): the fingers hide it from both cameras.
    Fingers within ``hold_margin_m`` wider than the moved block, and at most
    ``empty_grasp_margin_m`` narrower, hold it. A block put down stays where it was let go of
    (``placed_anchors``), and the blocks under one the fingers close on where they were seen
    (``support_anchors``, within ``support_radius_m`` in xy), until ``placed_doubt_frames``
    estimates in a row lie ``placed_trust_m`` away. Stacks of blocks never held take their
    median xy (``align_stacks``).
    """

    prefix: ClassVar[str] = "tracking"
    _ranges: ClassVar[dict[str, tuple[float, float, bool]]] = {
        "median_window": (1, 1000, True), "occlusion_radius_m": (0.0, 0.5, False),
        "hold_margin_m": (0.0, 0.05, False), "empty_grasp_margin_m": (0.0, 0.05, False),
        "placed_trust_m": (0.0, 1.0, False), "placed_doubt_frames": (1, 10_000, True),
        "support_radius_m": (0.0, 0.5, False),
    }
    median_window: int = 5
    occlusion_radius_m: float = 0.06
    hold_margin_m: float = 0.006
    empty_grasp_margin_m: float = 0.01
    placed_anchors: bool = True
    support_anchors: bool = True
    placed_trust_m: float = 0.05
    placed_doubt_frames: int = 10
    support_radius_m: float = 0.05
    align_stacks: bool = True


@dataclass(frozen=True)
class SubstepProbabilities(_Group):
    """A probability per sub-step (``handover.stall_done_probability.<substep>``)."""

    prefix: ClassVar[str] = "handover.stall_done_probability"
    _ranges: ClassVar[dict[str, tuple[float, float, bool]]] = {
        name: (0.0, 1.0, False) for name in ("reach_pick", "grasp", "reach_place", "release")}
    reach_pick: float = 0.0
    grasp: float = 0.15
    reach_place: float = 0.15
    release: float = 0.15


@dataclass(frozen=True)
class HandoverConfig(_Group):
    """When one sub-policy hands over to the next (:mod:`nsm_agent.agent.executor`).

    A sub-policy ends when its learned termination says more than ``termination_threshold``
    on ``termination_confirm`` frames in a row. With ``stall`` on, one whose arm and fingers
    stood still (within ``stall_motion_m``) for ``stall_steps`` steps while its termination said
    at least ``stall_done_probability`` hands over too; a reach-pick within
    ``reach_arrived_m`` of its aim after ``reach_arrived_stall_steps``. With ``aperture_check``
    on, fingers that closed well past the moved block's width end the grasp as a miss at once.
    """

    prefix: ClassVar[str] = "handover"
    _ranges: ClassVar[dict[str, tuple[float, float, bool]]] = {
        "termination_threshold": (0.0, 1.0, False), "termination_confirm": (1, 1000, True),
        "stall_steps": (1, 10_000, True), "reach_arrived_stall_steps": (1, 10_000, True),
        "reach_arrived_m": (0.0, 1.0, False), "stall_motion_m": (0.0, 1.0, False),
    }
    termination_threshold: float = 0.5
    termination_confirm: int = 2
    stall: bool = True
    stall_steps: int = 25
    reach_arrived_stall_steps: int = 10
    reach_arrived_m: float = 0.015
    stall_motion_m: float = 0.002
    stall_done_probability: SubstepProbabilities = field(default_factory=SubstepProbabilities)
    aperture_check: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.reach_arrived_stall_steps > self.stall_steps:
            raise ConfigError(f"nsm agent: handover.reach_arrived_stall_steps ({self.reach_arrived_stall_steps}) "
                              f"must be at most handover.stall_steps ({self.stall_steps})")


@dataclass(frozen=True)
class GraspSearchConfig(_Group):
    """Where the reach and grasp aim after grasps of a block that missed it.

    The n-th retry aims ``offsets[n % len(offsets)]`` of the block's half size off its estimate
    along the agentview camera's horizontal viewing direction, the direction one camera
    resolves worst. ``enabled = false`` (or ``offsets = [0]``) always aims at the estimate.
    """

    prefix: ClassVar[str] = "grasp_search"
    enabled: bool = True
    offsets: tuple[float, ...] = (0.0, 1.0, -1.0, 2.0, -2.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        offsets = self.offsets
        if isinstance(offsets, list):
            object.__setattr__(self, "offsets", tuple(offsets))
            offsets = self.offsets
        if not isinstance(offsets, tuple) or not offsets:
            raise ConfigError(f"nsm agent: grasp_search.offsets must be a non-empty list of numbers, got {offsets!r}")
        for k, value in enumerate(offsets):
            check_number(f"grasp_search.offsets[{k}]", value, -10.0, 10.0)


@dataclass(frozen=True)
class RecoveryConfig(_Group):
    """What follows a failed sub-step (:mod:`nsm_agent.agent.recovery`).

    With ``back_off`` on, the arm opens and rises straight up to ``back_off_height_m`` above the
    table (a proportional command, gain ``back_off_gain``, at most ``back_off_max_speed``;
    ``back_off_steps`` at most) and holds until the estimates are fresh; then the agent replans.
    With it off nothing is recovered: a sub-step that times out hands over to the next, and
    missed grasps are not looked for (the paper's runner). A replan without a plan
    holds still ``reperceive_steps`` steps and looks again, ``reperceive_tries`` times. A block
    off its support by more than ``stray_radius_m`` is put back first (``replace_stray``).
    After ``max_recoveries`` recoveries the episode ends.
    """

    prefix: ClassVar[str] = "recovery"
    _ranges: ClassVar[dict[str, tuple[float, float, bool]]] = {
        "back_off_height_m": (0.0, 1.0, False), "back_off_steps": (0, 10_000, True),
        "back_off_gain": (0.0, 1000.0, False), "back_off_max_speed": (0.0, 1.0, False),
        "back_off_tolerance_m": (0.0, 1.0, False), "reperceive_steps": (0, 10_000, True),
        "reperceive_tries": (0, 1000, True), "max_recoveries": (0, 10_000, True),
        "stray_radius_m": (0.0, 1.0, False),
    }
    back_off: bool = True
    back_off_height_m: float = 0.18
    back_off_steps: int = 60
    back_off_gain: float = 12.0
    back_off_max_speed: float = 0.6
    back_off_tolerance_m: float = 0.01
    reperceive_steps: int = 15
    reperceive_tries: int = 3
    max_recoveries: int = 10
    replace_stray: bool = True
    stray_radius_m: float = 0.025


@dataclass(frozen=True)
class TimeoutConfig(_Group):
    """A sub-step that runs ``factor`` times longer than its longest demonstration (at least
    ``floor`` steps, at most ``cap``) has failed; ``cap`` for every sub-step whose model does
    not record its demonstrations' lengths."""

    prefix: ClassVar[str] = "timeouts"
    _ranges: ClassVar[dict[str, tuple[float, float, bool]]] = {
        "factor": (0.0, 1000.0, False), "floor": (1, 100_000, True), "cap": (1, 100_000, True)}
    factor: float = 2.0
    floor: int = 40
    cap: int = 200


@dataclass(frozen=True)
class PlanningConfig(_Group):
    """The planner, and what the agent plans from (:mod:`nsm_agent.agent.planning`).

    With ``replan_each_operator`` on, after each operator the rest of the plan is checked
    against what is seen and the agent replans when it no longer reaches the goal. A scene
    without a plan is planned from its nearest legal configuration (``nearest_configuration``).
    """

    prefix: ClassVar[str] = "planning"
    planner: str = "auto"
    replan_each_operator: bool = True
    nearest_configuration: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.planner not in PLANNERS:
            raise ConfigError(f"nsm agent: planning.planner must be one of {list(PLANNERS)}, got {self.planner!r}")


