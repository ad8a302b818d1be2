"""Device sources: one module per kind (NVML, RAPL, CPU estimate, utilisation) and discovery."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from types import ModuleType

from energy_meter.errors import ConfigError, SourceUnavailableError
from energy_meter.provenance import Provenance
from energy_meter.sources.base import (
    Discovery,
    Quantity,
    Reading,
    Source,
    SourceInfo,
    Unavailable,
)
from energy_meter.sources.cpu_estimate import (
    CPU_CURVES,
    TRACKING_MODES,
    CpuEstimate,
    CpuPowerModel,
    check_choice,
    resolve_model,
)
from energy_meter.sources.nvml import discover_nvml
from energy_meter.sources.rapl import DEFAULT_ROOT, discover_rapl
from energy_meter.sources.utilization import CpuUtilization, ProcessTreeTimes, ProcessUtilization

__all__ = [
    "CPU_CHOICES",
    "CPU_CURVES",
    "TRACKING_MODES",
    "CpuEstimate",
    "CpuPowerModel",
    "CpuUtilization",
    "Discovery",
    "ProcessTreeTimes",
    "ProcessUtilization",
    "Quantity",
    "Reading",
    "Source",
    "SourceInfo",
    "Unavailable",
    "discover",
    "parse_gpus",
]

CPU_CHOICES = ("auto", "rapl", "estimate", "none")


def parse_gpus(value: str | Sequence[int]) -> str | list[int]:
    """``"auto"``, ``"none"``, a list of indices, or a comma list like ``"0,1"`` -> normalised."""
    if not isinstance(value, str):
        indices = list(value)
        for index in indices:
            if isinstance(index, bool) or not isinstance(index, int):
                raise ConfigError(f"GPU indices must be integers, got {index!r}")
        return indices
    if value in ("auto", "none"):
        return value
    try:
        return [int(part) for part in value.split(",") if part.strip()]
    except ValueError:
        raise ConfigError(
            f"invalid GPU selection {value!r}: use 'auto', 'none' or indices like '0,1'"
        ) from None


def discover(
    gpus: str | Sequence[int] = "auto",
    cpu: str = "auto",
    *,
    tdp_w: float | None = None,
    cpu_idle_w: float | None = None,
    rapl_root: Path | str = DEFAULT_ROOT,
    nvml: ModuleType | None = None,
    environ: Mapping[str, str] | None = None,
    clock: Callable[[], float] = time.monotonic,
    tracking: str = "machine",
    cpu_curve: str = "linear",
    pid: int | None = None,
) -> Discovery:
    """Every source that can be read here, and every device that cannot (with the reason).

    ``cpu``: ``"auto"`` (RAPL where readable, else the estimate), ``"rapl"`` (RAPL or an
    error), ``"estimate"`` (always the estimate) or ``"none"``. System-wide CPU
    utilisation is always sampled. ``tracking="process"`` also samples the CPU time of
    process ``pid`` (default: this one) and its descendants, and makes the CPU estimate
    that tree's share (device ``cpu:process``); RAPL and NVML stay whole-device.
    ``cpu_curve``: ``"linear"`` or ``"cubic"`` (CodeCarbon's machine mode), see
    :mod:`energy_meter.sources.cpu_estimate`.
    """
    if cpu not in CPU_CHOICES:
        raise ConfigError(f"unknown CPU source {cpu!r}: valid choices are {', '.join(CPU_CHOICES)}")
    check_choice(tracking, TRACKING_MODES, "CPU tracking mode")
    check_choice(cpu_curve, CPU_CURVES, "CPU power curve")
    tree = ProcessTreeTimes(pid) if tracking == "process" else None

    def estimate() -> CpuEstimate:
        model = resolve_model(tdp_w, cpu_idle_w, curve=cpu_curve)
        return CpuEstimate(model, clock=clock, tracking=tracking, process_times=tree)

    selection = parse_gpus(gpus)
    found = Discovery()
    if selection != "none" and selection != []:
        found.extend(discover_nvml(selection, nvml=nvml, environ=environ))
    if cpu in ("auto", "rapl"):
        rapl = discover_rapl(rapl_root)
        measured_cpu = [s for s in rapl.sources if s.info.kind == "cpu"]
        if cpu == "rapl" and not measured_cpu:
            found.close()
            reasons = rapl.unavailable or [Unavailable("cpu", "cpu", "RAPL", "no package zone")]
            raise SourceUnavailableError(
                "RAPL was asked for but cannot be read: " + "; ".join(u.reason for u in reasons),
                reasons[0].fix,
            )
        if not measured_cpu:
            rapl.unavailable = [replace(u, affects_totals=False) for u in rapl.unavailable]
            found.extend(rapl)
            found.sources.append(estimate())
        else:
            found.extend(rapl)
    elif cpu == "estimate":
        found.sources.append(estimate())
    found.sources.append(CpuUtilization())
    if tree is not None:
        found.sources.append(ProcessUtilization(tree))
        if any(s.info.provenance is not Provenance.ESTIMATED for s in found.sources
               if s.info.quantity is Quantity.ENERGY):
            found.notes.append(
                f"process tracking: RAPL and NVML figures cover whole devices (every process); "
                f"the share of CPU time used by process {tree.pid} and its descendants is "
                "utilization['cpu:process']"
            )
    return found
