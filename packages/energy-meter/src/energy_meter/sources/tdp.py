"""Thermal design power of common CPUs, for the CPU estimate when there is no RAPL.

Values are the vendors' published TDP / base power (Intel ark.intel.com "Processor Base
Power" or "TDP", AMD product pages "Default TDP") and thread counts. Patterns are matched
against the CPU model string in order, so more specific ones come first.
"""

from __future__ import annotations

import platform
import re
import statistics
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class CpuSpec:
    """Published TDP of one CPU model and its logical CPU (thread) count."""

    pattern: str  # regular expression searched in the model string
    model: str
    tdp_w: float
    threads: int

    @property
    def watts_per_thread(self) -> float:
        """TDP shared evenly over the logical CPUs."""
        return self.tdp_w / self.threads


TDP_TABLE: tuple[CpuSpec, ...] = (
    CpuSpec(r"i9-14900K\b", "Intel Core i9-14900K", 125, 32),
    CpuSpec(r"i9-13900K\b", "Intel Core i9-13900K", 125, 32),
    CpuSpec(r"i9-12900K\b", "Intel Core i9-12900K", 125, 24),
    CpuSpec(r"i7-13700K\b", "Intel Core i7-13700K", 125, 24),
    CpuSpec(r"i7-12700K\b", "Intel Core i7-12700K", 125, 20),
    CpuSpec(r"i5-13600K\b", "Intel Core i5-13600K", 125, 20),
    CpuSpec(r"i7-8700K\b", "Intel Core i7-8700K", 95, 12),
    CpuSpec(r"Xeon.*Platinum 8480\+", "Intel Xeon Platinum 8480+", 350, 112),
    CpuSpec(r"Xeon.*Platinum 8380\b", "Intel Xeon Platinum 8380", 270, 80),
    CpuSpec(r"Xeon.*Gold 6248(?!R)\b", "Intel Xeon Gold 6248", 150, 40),
    CpuSpec(r"Xeon.*Gold 6130\b", "Intel Xeon Gold 6130", 125, 32),
    CpuSpec(r"Xeon.*Silver 4210(?!R)\b", "Intel Xeon Silver 4210", 85, 20),
    CpuSpec(r"Xeon.*E5-2690 v4", "Intel Xeon E5-2690 v4", 135, 28),
    CpuSpec(r"Ryzen 9 7950X3D", "AMD Ryzen 9 7950X3D", 120, 32),
    CpuSpec(r"Ryzen 9 7950X\b", "AMD Ryzen 9 7950X", 170, 32),
    CpuSpec(r"Ryzen 9 5950X\b", "AMD Ryzen 9 5950X", 105, 32),
    CpuSpec(r"Ryzen 9 5900X\b", "AMD Ryzen 9 5900X", 105, 24),
    CpuSpec(r"Ryzen 7 7700X\b", "AMD Ryzen 7 7700X", 105, 16),
    CpuSpec(r"Ryzen 7 5800X\b", "AMD Ryzen 7 5800X", 105, 16),
    CpuSpec(r"Threadripper 3990X", "AMD Ryzen Threadripper 3990X", 280, 128),
    CpuSpec(r"EPYC 7742\b", "AMD EPYC 7742", 225, 128),
    CpuSpec(r"EPYC 7763\b", "AMD EPYC 7763", 280, 128),
    CpuSpec(r"EPYC 9654\b", "AMD EPYC 9654", 360, 192),
)

#: For a CPU not in the table: the median TDP per logical CPU over the table (watts).
DEFAULT_WATTS_PER_THREAD = round(statistics.median(s.watts_per_thread for s in TDP_TABLE), 2)


def lookup(model_name: str) -> CpuSpec | None:
    """The first table entry whose pattern occurs in ``model_name``, or None."""
    for spec in TDP_TABLE:
        if re.search(spec.pattern, model_name):
            return spec
    return None


def cpu_model_name(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    """The CPU model string (``model name`` in /proc/cpuinfo, else ``platform.processor()``)."""
    try:
        for line in cpuinfo.read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and value.strip():
                return value.strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"
