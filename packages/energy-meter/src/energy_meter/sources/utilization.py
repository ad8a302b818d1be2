"""System-wide CPU utilisation from psutil's cumulative CPU times.

The busy time of the CPUs this process may run on is a counter (seconds), so a window's
utilisation is exact up to the kernel's clock tick: busy seconds gained / (CPUs x duration).
GPU utilisation comes from NVML (:class:`energy_meter.sources.nvml.NvmlUtilization`).
"""

from __future__ import annotations

import os

import psutil

from energy_meter.provenance import Provenance
from energy_meter.sources.base import Quantity, Reading, Source, SourceInfo


def usable_cpus() -> list[int]:
    """Indices of the logical CPUs this process may run on."""
    try:
        return sorted(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return list(range(psutil.cpu_count() or 1))


def clock_tick_s() -> float:
    """Resolution of the kernel's CPU time accounting (1 / USER_HZ)."""
    try:
        return 1.0 / os.sysconf("SC_CLK_TCK")
    except (AttributeError, ValueError, OSError):
        return 0.01


def busy_and_total(cpus: list[int]) -> tuple[float, float]:
    """Summed busy and total CPU seconds of ``cpus`` (psutil's definition of busy)."""
    per_cpu = psutil.cpu_times(percpu=True)
    busy = total = 0.0
    for index in cpus:
        if index >= len(per_cpu):
            continue
        times = per_cpu[index]
        all_time = sum(times)
        # guest time is already counted in user/nice on Linux
        all_time -= getattr(times, "guest", 0.0) + getattr(times, "guest_nice", 0.0)
        idle = times.idle + getattr(times, "iowait", 0.0)
        busy += all_time - idle
        total += all_time
    return busy, total


class CpuUtilization(Source):
    """Busy seconds per usable CPU, a counter: window utilisation = 100 x gain / duration."""

    def __init__(self, cpus: list[int] | None = None) -> None:
        self.cpus = usable_cpus() if cpus is None else list(cpus)
        self.info = SourceInfo(
            device="cpu:all",
            kind="cpu",
            quantity=Quantity.UTILIZATION,
            reading=Reading.COUNTER,
            provenance=Provenance.COUNTER,
            name=f"CPU utilisation ({len(self.cpus)} logical CPUs)",
            method="psutil.cpu_times(percpu=True): busy = total - idle - iowait",
            unit="s",
            update_period_s=clock_tick_s(),
        )

    def read(self) -> float:
        busy, _total = busy_and_total(self.cpus)
        return busy / max(len(self.cpus), 1)
