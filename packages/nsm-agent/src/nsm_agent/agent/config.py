"""Every runtime constant and option of the NSM agent, in one frozen configuration.

:class:`NSMAgentConfig` nests one group per concern (``tracking``, ``handover``,
``grasp_search``, ``recovery``, ``timeouts``, ``planning``: :mod:`nsm_agent.agent.groups`);
each field is validated when the configuration is made, and a bad value names its dotted key
and valid range. The defaults are the shipped agent's. ``hanoi-bench run --agent nsm
--agent-opt recovery.max_recoveries=0`` sets one field by its dotted name
(:meth:`NSMAgentConfig.from_options`); the effective configuration
(:meth:`NSMAgentConfig.to_dict`) goes into every results header as ``agent_config``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from nsm_agent.agent.groups import (
    PLANNERS,
    ConfigError,
    GraspSearchConfig,
    HandoverConfig,
    PlanningConfig,
    RecoveryConfig,
    SubstepProbabilities,
    TimeoutConfig,
    TrackingConfig,
    check_number,
)

__all__ = [
    "ALIASES",
    "PLANNERS",
    "PRESETS",
    "ConfigError",
    "GraspSearchConfig",
    "HandoverConfig",
    "NSMAgentConfig",
    "PlanningConfig",
    "RecoveryConfig",
    "SubstepProbabilities",
    "TimeoutConfig",
    "TrackingConfig",
]

# Flat option names of earlier versions, still accepted (``--agent-opt max_recoveries=3``).
ALIASES = {
    "planner": "planning.planner",
    "substep_timeout": "timeouts.cap",
    "max_recoveries": "recovery.max_recoveries",
    "median_window": "tracking.median_window",
    "occlusion_radius": "tracking.occlusion_radius_m",
}


PRESETS = ("full", "paper")


@dataclass(frozen=True)
class NSMAgentConfig:
    """The NSM agent's whole runtime configuration (see the module docstring).

    ``preset`` names the base the other fields were set on: ``full`` (the defaults: every
    rule on) or ``paper`` (the paper's runner: plan once from the perceived start, each
    sub-policy ends on its learned termination or its timeout, the next operator follows
    whatever happened; no recovery, grasp search, re-placing, nearest configuration, stall
    hand-over, aperture check, and estimates from single frames without occlusion freezing,
    anchors or stack alignment). See :meth:`preset_options`.
    """

    preset: str = "full"
    seed: int = 0
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    handover: HandoverConfig = field(default_factory=HandoverConfig)
    grasp_search: GraspSearchConfig = field(default_factory=GraspSearchConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    timeouts: TimeoutConfig = field(default_factory=TimeoutConfig)
    planning: PlanningConfig = field(default_factory=PlanningConfig)

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise ConfigError(f"nsm agent: preset must be one of {list(PRESETS)}, got {self.preset!r}")
        check_number("seed", self.seed, 0, integer=True)

    @staticmethod
    def preset_options(preset: str) -> dict[str, Any]:
        """The dotted options a preset sets on the defaults."""
        if preset not in PRESETS:
            raise ConfigError(f"nsm agent: preset must be one of {list(PRESETS)}, got {preset!r}")
        if preset == "full":
            return {}
        return {
            "planning.replan_each_operator": False, "planning.nearest_configuration": False,
            "recovery.back_off": False, "recovery.replace_stray": False, "grasp_search.enabled": False,
            "handover.stall": False, "handover.aperture_check": False, "tracking.median_window": 1,
            "tracking.occlusion_radius_m": 0.0, "tracking.placed_anchors": False,
            "tracking.support_anchors": False, "tracking.align_stacks": False,
        }

    def to_dict(self) -> dict[str, Any]:
        """The configuration as nested JSON values (tuples as lists)."""
        return _jsonable(dataclasses.asdict(self))

    @classmethod
    def keys(cls) -> list[str]:
        """Every settable dotted key, in declaration order."""
        return list(_flatten(dataclasses.asdict(cls())))

    @classmethod
    def from_options(cls, options: Mapping[str, Any] | None = None) -> NSMAgentConfig:
        """The defaults (or ``options["preset"]``'s) with ``options`` (dotted keys, or the aliases in
        ``ALIASES``) set."""
        options = dict(options or {})
        preset = options.pop("preset", "full")
        nested: dict[str, Any] = dataclasses.asdict(cls())
        nested["preset"] = preset
        valid = cls.keys()
        for raw, value in {**cls.preset_options(preset), **options}.items():
            key = ALIASES.get(raw, raw)
            if key not in valid:
                raise ConfigError(f"nsm agent: unknown option {raw!r}; valid keys are model, {', '.join(valid)} "
                                  f"(and the aliases {', '.join(ALIASES)})")
            *path, leaf = key.split(".")
            target = nested
            for part in path:
                target = target[part]
            target[leaf] = tuple(value) if isinstance(value, list) else value
        return cls._build(nested)

    @classmethod
    def _build(cls, nested: Mapping[str, Any]) -> NSMAgentConfig:
        handover = dict(nested["handover"])
        handover["stall_done_probability"] = SubstepProbabilities(**handover["stall_done_probability"])
        return cls(
            preset=nested["preset"], seed=nested["seed"],
            tracking=TrackingConfig(**nested["tracking"]), handover=HandoverConfig(**handover),
            grasp_search=GraspSearchConfig(**nested["grasp_search"]), recovery=RecoveryConfig(**nested["recovery"]),
            timeouts=TimeoutConfig(**nested["timeouts"]), planning=PlanningConfig(**nested["planning"]),
        )

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> NSMAgentConfig:
        """Read :meth:`to_dict`'s output back (unknown keys are refused)."""
        return cls.from_options(_flatten(doc))


def _flatten(doc: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in doc.items():
        if isinstance(v, Mapping):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value
