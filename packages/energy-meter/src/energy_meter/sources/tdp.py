"""Thermal design power of CPUs, for the CPU estimate when there is no RAPL.

Two tables, in this order:

1. :data:`TDP_TABLE`: 23 common CPUs with the vendors' published TDP / base power (Intel
   ark.intel.com "Processor Base Power" or "TDP", AMD product pages "Default TDP") *and*
   thread counts, so the TDP can be shared over the logical CPUs this process may use.
   Patterns are matched against the CPU model string in order, more specific ones first.
2. CodeCarbon's ``cpu_power.csv`` (about 4,900 models, ``Name,TDP``), shipped in
   ``energy_meter/data`` (see its NOTICE.md). The model string is normalised (``(R)``,
   ``(TM)``, ``CPU``, ``@ 2.50GHz``, ``N-Core Processor``, ``13th Gen`` removed) and must
   equal a table name exactly: no fuzzy matching, so a near miss is not taken for another
   CPU. The table has no thread counts, so the package is assumed to have as many logical
   CPUs per socket as this machine shows (in a VM that sees part of a package this
   overstates the share, and the basis says so).

A CPU in neither table gets :data:`DEFAULT_WATTS_PER_THREAD` W per usable logical CPU (the
median TDP per thread of table 1). CodeCarbon gives an unknown CPU a flat 85 W instead.
"""

from __future__ import annotations

import csv
import functools
import os
import platform
import re
import statistics
from dataclasses import dataclass
from importlib import resources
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


CPU_POWER_CSV = "cpu_power.csv"


def _normalise(name: str) -> str:
    """Lower-case model name without trademarks, frequency, core count and generation words."""
    text = re.sub(r"\((?:R|TM|C)\)", " ", name, flags=re.IGNORECASE)
    text = re.sub(r"@\s*[\d.]+\s*[GM]Hz", " ", text, flags=re.IGNORECASE)
    text = re.sub(r"\b\d+(?:th|st|nd|rd) Gen\b", " ", text, flags=re.IGNORECASE)
    text = re.sub(r"\b\d+-Core\b", " ", text, flags=re.IGNORECASE)
    text = re.sub(r"\b(?:CPU|Processor|with Radeon Graphics)\b", " ", text, flags=re.IGNORECASE)
    return " ".join(text.split()).lower()


@functools.cache
def codecarbon_table() -> dict[str, tuple[str, float]]:
    """CodeCarbon's CPU TDP table: normalised name -> (name, TDP in W)."""
    text = resources.files("energy_meter").joinpath("data", CPU_POWER_CSV).read_text()
    table: dict[str, tuple[str, float]] = {}
    for row in csv.DictReader(text.splitlines()):
        try:
            tdp = float(row["TDP"])
        except (TypeError, ValueError):
            continue
        if tdp > 0:
            table.setdefault(_normalise(row["Name"]), (row["Name"], tdp))
    return table


def lookup_codecarbon(model_name: str) -> tuple[str, float] | None:
    """``(table name, TDP)`` of the CodeCarbon table entry equal to ``model_name`` once normalised."""
    return codecarbon_table().get(_normalise(model_name))


def sockets(cpuinfo: Path = Path("/proc/cpuinfo")) -> int:
    """Number of CPU packages (distinct ``physical id`` in /proc/cpuinfo; 1 if unknown)."""
    try:
        ids = {
            line.partition(":")[2].strip()
            for line in cpuinfo.read_text().splitlines()
            if line.partition(":")[0].strip() == "physical id"
        }
    except OSError:
        return 1
    return max(len(ids), 1)


def resolve_tdp(model_name: str, n_cpus: int, logical_cpus: int | None = None,
                n_sockets: int | None = None) -> tuple[float, str]:
    """``(TDP share in W, basis)`` for ``n_cpus`` usable logical CPUs of ``model_name``.

    ``logical_cpus``/``n_sockets`` describe this machine (default: ``os.cpu_count()`` and
    :func:`sockets`); they are used only for entries of the CodeCarbon table.
    """
    spec = lookup(model_name)
    if spec is not None:
        tdp = spec.tdp_w * n_cpus / spec.threads
        return tdp, (
            f"{tdp:.3g} W = {spec.model} {spec.tdp_w:g} W x {n_cpus}/{spec.threads} "
            "usable logical CPUs (TDP table)"
        )
    found = lookup_codecarbon(model_name)
    if found is not None:
        name, package_w = found
        logical = (os.cpu_count() or n_cpus) if logical_cpus is None else logical_cpus
        per_socket = max(logical // (sockets() if n_sockets is None else n_sockets), 1)
        tdp = package_w * n_cpus / per_socket
        return tdp, (
            f"{tdp:.3g} W = {name} {package_w:g} W (CodeCarbon's cpu_power.csv) x {n_cpus}/"
            f"{per_socket} usable logical CPUs; the table has no thread counts, so the package "
            "is assumed to have as many logical CPUs as this machine shows per socket (in a VM "
            "that sees part of the package, this overstates the share)"
        )
    tdp = n_cpus * DEFAULT_WATTS_PER_THREAD
    return tdp, (
        f"{tdp:.3g} W = {n_cpus} usable logical CPUs x {DEFAULT_WATTS_PER_THREAD:g} W "
        f"(CPU model {model_name!r} is in neither TDP table; default W per CPU, the median of "
        "the built-in table)"
    )
