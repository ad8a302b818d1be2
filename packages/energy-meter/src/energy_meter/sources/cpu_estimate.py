"""CPU power estimated from utilisation where no RAPL counter exists (VMs, containers).

Model: ``P = idle + (TDP - idle) x load ** k`` with ``idle = 0.1 x TDP`` unless given.

- ``curve="linear"`` (k = 1, the default): the linear utilisation model of Fan, Weber &
  Barroso (ISCA 2007), who found server power close to linear in CPU utilisation. It is
  also the only curve under which per-process shares add up: each process's share of the
  dynamic power is ``(TDP - idle) x its CPU share``, and the shares of all processes sum
  to the machine's dynamic power. On CodeCarbon's own load-versus-RAPL profiles
  (``codecarbon/data/hardware/cpu_load_profiling``, the all-cores runs of four CPUs,
  2025-01-14), with each CPU's highest reading as its TDP, the linear curve is off by a
  mean 6.3 / 22.3 / 10.2 / 14.3 % of that TDP (Xeon E5-2620 v3 / EPYC 8024P /
  Threadripper 1950X / Xeon E3-1240 v2) and the cubic one by 19.6 / 42.5 / 30.7 / 11.6 %.
- ``curve="cubic"`` (k = 3): CodeCarbon's machine mode (``codecarbon/external/hardware.py``,
  ``CPU._get_power_from_cpu_load``: ``TDP x (0.1 + 0.9 x load^3)``, the same formula
  with idle = 0.1 TDP). CodeCarbon also has a helper ``CPU._calculate_power_from_cpu_load``,
  ``max(TDP x load, 0.1 TDP)``, that only its tests call (CodeCarbon 3.3.3); earlier
  versions of this package described that helper as CodeCarbon's model.

``tracking="machine"`` (default) estimates the whole CPU set from system-wide utilisation
(every process counts). ``tracking="process"`` estimates one process tree: its share of
the machine's dynamic power, ``(P(machine load) - idle) x process load / machine load``,
which for the linear curve is ``(TDP - idle) x process load`` (the idle floor is the
machine's, not the process's). CodeCarbon's process mode is ``TDP x process load``: it
gives the process a share of the idle floor too, so it is higher by ``idle x process load``.
The tree's CPU seconds are counted when they appear, at the machine's dynamic energy per
busy CPU-second of that read interval: a descendant that ends between two looks at the
tree shows its whole time at once when it is reaped, and that time is attributed then,
not clipped to one interval's share (nor lost when the interval saw no clock tick).

``TDP`` is the share of the package this process can use (see :mod:`energy_meter.sources.tdp`).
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
from energy_meter.sources.tdp import cpu_model_name, resolve_tdp
from energy_meter.sources.utilization import busy_and_total, clock_tick_s, usable_cpus

DEFAULT_IDLE_FRACTION = 0.1
#: The load exponent of each named curve.
CPU_CURVES = {"linear": 1.0, "cubic": 3.0}
#: 1 = linear in load. Kept as a parameter for users who fit their own curve.
LOAD_EXPONENT = CPU_CURVES["linear"]
TRACKING_MODES = ("machine", "process")


def check_choice(value: str, choices: tuple[str, ...] | dict[str, float], what: str) -> str:
    """``value`` if it is one of ``choices``, else :class:`ConfigError` listing them."""
    if value not in choices:
        raise ConfigError(f"unknown {what} {value!r}: valid choices are {', '.join(choices)}")
    return value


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

    def process_power(self, machine_load: float, process_load: float) -> float:
        """A process tree's share of the dynamic power: ``(P(L) - idle) x l / L``.

        ``process_load`` (l) is the tree's CPU time over the CPUs' time, ``machine_load``
        (L) everyone's; l is clipped to [0, L]. Linear curve: ``(TDP - idle) x l``.
        """
        machine_load = min(max(machine_load, 0.0), 1.0)
        process_load = min(max(process_load, 0.0), machine_load)
        if machine_load <= 0.0:
            return 0.0
        return (self.power(machine_load) - self.idle_w) * process_load / machine_load

    def describe(self, tracking: str = "machine") -> str:
        """One line: the formula with its numbers."""
        load = "load" if self.exponent == 1 else f"load^{self.exponent:g}"
        if tracking == "process":
            formula = (
                f"P = ({self.tdp_w:.3g} - {self.idle_w:.3g}) W x process load"
                if self.exponent == 1
                else f"P = (P(machine load) - {self.idle_w:.3g} W) x process load / machine load, "
                f"P(L) = {self.idle_w:.3g} W + ({self.tdp_w:.3g} - {self.idle_w:.3g}) W x L^{self.exponent:g}"
            )
            return f"{formula}; TDP {self.basis}"
        return (
            f"P = {self.idle_w:.3g} W + ({self.tdp_w:.3g} - {self.idle_w:.3g}) W x {load}; "
            f"TDP {self.basis}"
        )


def resolve_model(
    tdp_w: float | None = None,
    idle_w: float | None = None,
    model_name: str | None = None,
    n_cpus: int | None = None,
    curve: str = "linear",
) -> CpuPowerModel:
    """The power model for this machine: user values first, then the TDP tables, then the default."""
    check_choice(curve, CPU_CURVES, "CPU power curve")
    model_name = cpu_model_name() if model_name is None else model_name
    n_cpus = len(usable_cpus()) if n_cpus is None else n_cpus
    if tdp_w is not None:
        basis = f"{tdp_w:g} W given by the user"
        tdp = float(tdp_w)
    else:
        tdp, basis = resolve_tdp(model_name, n_cpus)
    idle = DEFAULT_IDLE_FRACTION * tdp if idle_w is None else float(idle_w)
    return CpuPowerModel(tdp, idle, basis, CPU_CURVES[curve])


class CpuEstimate(Source):
    """Estimated cumulative CPU energy (J): model power at the load of each read interval.

    ``tracking="machine"``: device ``cpu:all``, power from system-wide utilisation.
    ``tracking="process"``: device ``cpu:process``, the share of ``process_times`` (a
    cumulative CPU-seconds counter of one process tree, e.g.
    :class:`~energy_meter.sources.utilization.ProcessTreeTimes`).
    """

    def __init__(
        self,
        model: CpuPowerModel,
        cpus: list[int] | None = None,
        clock: Callable[[], float] = time.monotonic,
        times: Callable[[list[int]], tuple[float, float]] = busy_and_total,
        tracking: str = "machine",
        process_times: Callable[[], float] | None = None,
    ) -> None:
        check_choice(tracking, TRACKING_MODES, "CPU tracking mode")
        if tracking == "process" and process_times is None:
            raise ConfigError("tracking='process' needs process_times, the process tree's CPU seconds")
        self.model = model
        self.tracking = tracking
        self.cpus = usable_cpus() if cpus is None else list(cpus)
        self._clock = clock
        self._times = times
        self._process_times = process_times
        self._last_t, self._last_busy, self._last_total, self._last_proc = self._stamped_times()
        self._power = model.power(0.0)  # machine mode: the power of the last interval
        # process mode: J per CPU-second the tree gains; until a busy interval is seen,
        # the full-load figure (exact for the linear curve at any load)
        self._joules_per_cpu_s = (model.power(1.0) - model.idle_w) / max(len(self.cpus), 1)
        self._energy_j = 0.0
        process = tracking == "process"
        self.info = SourceInfo(
            device="cpu:process" if process else "cpu:all",
            kind="cpu",
            quantity=Quantity.ENERGY,
            reading=Reading.COUNTER,
            provenance=Provenance.ESTIMATED,
            name=(
                f"CPU estimate ({len(self.cpus)} logical CPUs, {cpu_model_name()}"
                + (", this process tree's share)" if process else ")")
            ),
            method=f"estimate from utilisation: {model.describe(tracking)}",
            unit="J",
            update_period_s=clock_tick_s(),
            notes=("estimated from utilisation and a power model, not measured",),
        )

    def _stamped_times(self) -> tuple[float, float, float, float]:
        """``(t, busy, total, process)``: CPU times stamped at the middle of their read, as
        the sampler stamps readings, so the integrated energy and the trace's timestamps
        describe the same interval."""
        before = self._clock()
        busy, total = self._times(self.cpus)
        proc = self._process_times() if self._process_times is not None else 0.0
        return (before + self._clock()) / 2.0, busy, total, proc

    def read(self) -> float:
        now, busy, total, proc = self._stamped_times()
        elapsed = max(now - self._last_t, 0.0)
        busy_s = busy - self._last_busy
        if self.tracking == "process":
            if busy_s > 0.0 and elapsed > 0.0:
                # the machine's dynamic energy over its busy CPU-seconds in this interval
                load = busy_s / (total - self._last_total)
                self._joules_per_cpu_s = (self.model.power(load) - self.model.idle_w) * elapsed / busy_s
            self._energy_j += max(proc - self._last_proc, 0.0) * self._joules_per_cpu_s
        else:
            if total > self._last_total:
                self._power = self.model.power(busy_s / (total - self._last_total))
            self._energy_j += self._power * elapsed
        self._last_t, self._last_busy, self._last_total, self._last_proc = now, busy, total, proc
        return self._energy_j
