"""The one interface every source implements, and what discovery returns."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from energy_meter.provenance import Provenance


class Quantity(StrEnum):
    """What a source reads."""

    ENERGY = "energy"  # cumulative joules (a counter) or watts (a power gauge)
    UTILIZATION = "utilization"  # busy fraction


class Reading(StrEnum):
    """How a source's values are turned into a window figure."""

    COUNTER = "counter"  # cumulative: the window figure is the difference at its ends
    GAUGE = "gauge"  # instantaneous: the window figure is the time integral / mean


@dataclass(frozen=True)
class SourceInfo:
    """What a source measures and how; the ``describe`` half of the interface.

    ``device`` is the id reported in results (``gpu:0``, ``cpu:0`` for RAPL package 0,
    ``dram:0``, ``cpu:all`` for all CPUs together). ``unit`` is the unit of ``read()``:
    ``J`` (energy counter), ``W`` (power gauge), ``%`` (utilisation gauge) or ``s``
    (busy seconds per CPU, a utilisation counter).
    """

    device: str
    kind: str  # "gpu", "cpu" or "dram"
    quantity: Quantity
    reading: Reading
    provenance: Provenance
    name: str
    method: str
    unit: str
    update_period_s: float | None = None  # nominal: how often the value changes
    wrap_period_s: float | None = None  # shortest time in which the counter can wrap
    notes: tuple[str, ...] = ()
    serial: str | None = None  # a stable hardware identity where one exists (GPU UUID)

    @property
    def id(self) -> str:
        """Unique id of this channel: ``device/quantity``."""
        return f"{self.device}/{self.quantity.value}"

    @property
    def max_poll_interval_s(self) -> float | None:
        """Longest allowed gap between reads (two reads per shortest wrap period)."""
        return None if self.wrap_period_s is None else self.wrap_period_s / 2.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description."""
        return {
            "device": self.device,
            "kind": self.kind,
            "quantity": self.quantity.value,
            "reading": self.reading.value,
            "provenance": self.provenance.value,
            "name": self.name,
            "method": self.method,
            "unit": self.unit,
            "update_period_s": self.update_period_s,
            "wrap_period_s": self.wrap_period_s,
            "notes": list(self.notes),
            "serial": self.serial,
        }


class Source(ABC):
    """One channel of one device: ``info`` describes it, ``read()`` returns its current value."""

    info: SourceInfo

    @abstractmethod
    def read(self) -> float:
        """Current value in ``info.unit``.

        Raises :class:`~energy_meter.errors.SourceReadError` when the read fails and
        :class:`~energy_meter.errors.CounterDiscontinuity` when a counter jumped.
        """

    def close(self) -> None:  # noqa: B027 - optional hook, most sources hold nothing
        """Release what the source holds (default: nothing)."""


@dataclass(frozen=True)
class Unavailable:
    """A device that cannot be measured, and why.

    ``affects_totals`` is False when nothing is lost by not measuring it: no NVIDIA driver
    (so no GPU the workload could use) or RAPL missing while the CPU estimate covers the
    CPU. Such entries become notes in results; the others appear as devices whose figures
    are unavailable, and make the totals incomplete.
    """

    device: str
    kind: str
    name: str
    reason: str
    fix: str | None = None
    affects_totals: bool = True

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description."""
        return {
            "device": self.device,
            "kind": self.kind,
            "name": self.name,
            "reason": self.reason,
            "fix": self.fix,
            "affects_totals": self.affects_totals,
        }


@dataclass
class Discovery:
    """Sources found, devices that cannot be measured, and notes on what was skipped."""

    sources: list[Source] = field(default_factory=list)
    unavailable: list[Unavailable] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    closers: list[Callable[[], None]] = field(default_factory=list)

    def extend(self, other: Discovery) -> None:
        """Add another discovery's findings to this one."""
        self.sources.extend(other.sources)
        self.unavailable.extend(other.unavailable)
        self.notes.extend(other.notes)
        self.closers.extend(other.closers)

    def close(self) -> None:
        """Close every source, then run the shared closers (e.g. ``nvmlShutdown``)."""
        for source in self.sources:
            source.close()
        for closer in self.closers:
            closer()
        self.closers.clear()
