"""What a model directory fixes about the agent's runtime configuration, and its digest.

``nsm-agent train`` records in the manifest's ``runtime`` block the figures of the training
data that runtime settings depend on: each sub-step's longest demonstration
(``substep_frames_max``, which the timeouts scale) and the range of heights above the table
the demonstrations start from (``start_heights_m``: a back-off must end inside it, where
the skills were shown to start). A model trained before that block existed gives the
lengths from its skills summary and no height range.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nsm_agent.agent.config import ConfigError, NSMAgentConfig

__all__ = ["RuntimeLimits", "model_digest", "runtime_limits"]


@dataclass(frozen=True)
class RuntimeLimits:
    """The training data's figures that runtime settings must agree with."""

    substep_frames_max: Mapping[str, int | None]
    start_heights_m: tuple[float, float] | None = None

    def fit(self, config: NSMAgentConfig, explicit: bool = False) -> NSMAgentConfig:
        """``config`` with its back-off height inside the demonstrations' start heights: a default
        outside them is moved to the nearest end of the range; a value the user set (``explicit``)
        outside them is refused (:class:`ConfigError`)."""
        h = config.recovery.back_off_height_m
        if self.start_heights_m is None or self.start_heights_m[0] <= h <= self.start_heights_m[1]:
            return config
        lo, hi = self.start_heights_m
        if explicit:
            raise ConfigError(f"nsm agent: recovery.back_off_height_m={h} lies outside the heights the model's "
                              f"demonstrations start from, [{lo:.3f}, {hi:.3f}] m above the table")
        recovery = dataclasses.replace(config.recovery, back_off_height_m=min(max(h, lo), hi))
        return dataclasses.replace(config, recovery=recovery)


def runtime_limits(manifest: Mapping[str, Any], skills_lengths: Mapping[str, int | None]) -> RuntimeLimits:
    """The manifest's ``runtime`` block, else the skills summary's lengths (older models)."""
    runtime = manifest.get("runtime")
    if not runtime:
        return RuntimeLimits(dict(skills_lengths))
    heights = runtime.get("start_heights_m")
    return RuntimeLimits(dict(runtime["substep_frames_max"]),
                         None if heights is None else (float(heights[0]), float(heights[1])))


def model_digest(directory: str | Path) -> str:
    """``sha256:<hex>`` over every file of a model directory (relative paths and contents)."""
    root = Path(directory)
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0")
        digest.update(hashlib.sha256(path.read_bytes()).digest())
    return f"sha256:{digest.hexdigest()}"
