"""CPU power estimated from utilisation where no RAPL counter exists (VMs, containers).

Model: the linear utilisation model of Fan, Weber & Barroso (ISCA 2007),
``P = idle + (TDP - idle) x load``, with ``idle = 0.1 x TDP`` unless given. CodeCarbon's
``cpu_load`` mode is close to it: ``max(TDP x load, 0.1 x TDP)`` (same at idle and at full
load; ours does not stay flat below 10 % load). ``TDP`` is the share of the package this
process can use: user-given, else the table value x (usable CPUs / CPU threads), else
usable CPUs x :data:`~energy_meter.sources.tdp.DEFAULT_WATTS_PER_THREAD`.
Every figure from this source is labelled ``estimated``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from energy_meter.errors import ConfigError
from energy_meter.provenance import Provenance
from energy_meter.sources.base import Quantity, Reading, Source, SourceInfo
from energy_meter.sources.tdp import DEFAULT_WATTS_PER_THREAD, cpu_model_name, lookup
from energy_meter.sources.utilization import busy_and_total, clock_tick_s, usable_cpus

DEFAULT_IDLE_FRACTION = 0.1
#: 1 = linear in load. Kept as a parameter for users who fit their own curve.
LOAD_EXPONENT = 1.0


@dataclass(frozen=True)
class CpuPowerModel:
    """``power(load) = idle_w + (tdp_w - idle_w) x load ** exponent``; ``basis`` says where TDP came from."""

    tdp_w: float
    idle_w: float
    basis: str
    exponent: float = LOAD_EXPONENT

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tdp_w) and self.tdp_w > 0):
            raise ConfigError(f"CPU TDP must be a positive number of watts, got {self.tdp_w!r}")
        if not (math.isfinite(self.idle_w) and 0 <= self.idle_w <= self.tdp_w):
            raise ConfigError(
                f"CPU idle power must be between 0 and the TDP ({self.tdp_w:g} W), got {self.idle_w!r}"
            )

    def power(self, load: float) -> float:
        """Estimated power in W at ``load`` in [0, 1] (clipped)."""
        load = min(max(load, 0.0), 1.0)
        return self.idle_w + (self.tdp_w - self.idle_w) * load**self.exponent

    def describe(self) -> str:
        """One line: the formula with its numbers."""
        load = "load" if self.exponent == 1 else f"load^{self.exponent:g}"
        return (
            f"P = {self.idle_w:.3g} W + ({self.tdp_w:.3g} - {self.idle_w:.3g}) W x {load}; "
            f"TDP {self.basis}"
        )


def resolve_model(
    tdp_w: float | None = None,
    idle_w: float | None = None,
    model_name: str | None = None,
    n_cpus: int | None = None,
) -> CpuPowerModel:
    """The power model for this machine: user values first, then the TDP table, then the default."""
    model_name = cpu_model_name() if model_name is None else model_name
    n_cpus = len(usable_cpus()) if n_cpus is None else n_cpus
    if tdp_w is not None:
        basis = f"{tdp_w:g} W given by the user"
        tdp = float(tdp_w)
    else:
        spec = lookup(model_name)
        if spec is not None:
            tdp = spec.tdp_w * n_cpus / spec.threads
            basis = (
                f"{tdp:.3g} W = {spec.model} {spec.tdp_w:g} W x {n_cpus}/{spec.threads} "
                "usable logical CPUs (TDP table)"
            )
        else:
            tdp = n_cpus * DEFAULT_WATTS_PER_THREAD
            basis = (
                f"{tdp:.3g} W = {n_cpus} usable logical CPUs x {DEFAULT_WATTS_PER_THREAD:g} W "
                f"(CPU model {model_name!r} is not in the TDP table; default W per CPU)"
            )
    idle = DEFAULT_IDLE_FRACTION * tdp if idle_w is None else float(idle_w)
    return CpuPowerModel(tdp, idle, basis)


class CpuEstimate(Source):
    """Estimated cumulative CPU energy (J): model power at the load of each read interval."""

    def __init__(
        self,
        model: CpuPowerModel,
        cpus: list[int] | None = None,
        clock: Callable[[], float] = time.monotonic,
        times: Callable[[list[int]], tuple[float, float]] = busy_and_total,
    ) -> None:
        self.model = model
        self.cpus = usable_cpus() if cpus is None else list(cpus)
        self._clock = clock
        self._times = times
        self._last_t, self._last_busy, self._last_total = self._stamped_times()
        self._load = 0.0
        self._energy_j = 0.0
        self.info = SourceInfo(
            device="cpu:all",
            kind="cpu",
            quantity=Quantity.ENERGY,
            reading=Reading.COUNTER,
            provenance=Provenance.ESTIMATED,
            name=f"CPU estimate ({len(self.cpus)} logical CPUs, {cpu_model_name()})",
            method=f"estimate from utilisation: {model.describe()}",
            unit="J",
            update_period_s=clock_tick_s(),
            notes=("estimated from utilisation and a power model, not measured",),
        )

    def _stamped_times(self) -> tuple[float, float, float]:
        """``(t, busy, total)``: CPU times stamped at the middle of their read, as the
        sampler stamps readings, so the integrated energy and the trace's timestamps
        describe the same interval."""
        before = self._clock()
        busy, total = self._times(self.cpus)
        return (before + self._clock()) / 2.0, busy, total

    def read(self) -> float:
        now, busy, total = self._stamped_times()
        if total > self._last_total:
            self._load = (busy - self._last_busy) / (total - self._last_total)
        self._energy_j += self.model.power(self._load) * max(now - self._last_t, 0.0)
        self._last_t, self._last_busy, self._last_total = now, busy, total
        return self._energy_j
