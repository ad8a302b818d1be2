"""Result objects: a figure with its provenance, per-device and total figures, one window.

Every object has ``to_dict()`` (stable keys, JSON-ready, no NaN) and ``from_dict()``;
the schema is documented in FORMAT.md (shipped inside the package).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from energy_meter.errors import ResultFormatError
from energy_meter.provenance import Provenance, weakest

WINDOW_FORMAT = "energy-meter-window"
FORMAT_VERSION = 1
CATEGORIES = ("gpu", "cpu", "dram")


def check_format(doc: Mapping[str, Any], expected: str) -> None:
    """Raise :class:`ResultFormatError` unless ``doc`` is ``expected`` at a known version."""
    if not isinstance(doc, Mapping) or doc.get("format") != expected:
        found = doc.get("format") if isinstance(doc, Mapping) else type(doc).__name__
        raise ResultFormatError(f"not an {expected!r} document (format: {found!r})")
    if doc.get("version") != FORMAT_VERSION:
        raise ResultFormatError(
            f"{expected} version {doc.get('version')!r} is not supported (this is version "
            f"{FORMAT_VERSION})"
        )


@dataclass(frozen=True)
class Figure:
    """One number, its unit and provenance; ``note`` explains approximations or absence."""

    value: float | None
    unit: str
    provenance: Provenance
    approximate: bool = False
    note: str | None = None

    def __post_init__(self) -> None:
        if self.value is not None and not math.isfinite(self.value):
            raise ValueError(f"figure value must be finite, got {self.value!r}")
        if (self.value is None) != (self.provenance is Provenance.UNAVAILABLE):
            raise ValueError("a figure has no value exactly when it is unavailable")

    @classmethod
    def unavailable(cls, unit: str, reason: str) -> Figure:
        """A figure that could not be obtained, with the reason."""
        return cls(None, unit, Provenance.UNAVAILABLE, False, reason)

    @property
    def available(self) -> bool:
        """Whether the figure has a value."""
        return self.value is not None

    def scaled(self, factor: float, unit: str) -> Figure:
        """The same figure times ``factor`` in ``unit`` (unavailable stays unavailable)."""
        if self.value is None:
            return Figure.unavailable(unit, self.note or "unavailable")
        return Figure(self.value * factor, unit, self.provenance, self.approximate, self.note)

    def to_dict(self) -> dict[str, Any]:
        """``{"value", "unit", "provenance", "approximate", "note"}``."""
        return {
            "value": self.value,
            "unit": self.unit,
            "provenance": self.provenance.value,
            "approximate": self.approximate,
            "note": self.note,
        }

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> Figure:
        """Inverse of :meth:`to_dict`."""
        return cls(
            None if doc["value"] is None else float(doc["value"]),
            doc["unit"],
            Provenance(doc["provenance"]),
            bool(doc.get("approximate", False)),
            doc.get("note"),
        )


def add_figures(figures: Sequence[Figure], unit: str) -> Figure:
    """Sum of ``figures``: unavailable if any part is, else the weakest provenance of the parts."""
    missing = [f for f in figures if not f.available]
    if missing or not figures:
        reasons = "; ".join(dict.fromkeys(f.note for f in missing if f.note)) or "nothing to add"
        return Figure.unavailable(unit, reasons)
    notes = [f.note for f in figures if f.note]
    return Figure(
        sum(f.value for f in figures),  # type: ignore[misc]
        unit,
        weakest(f.provenance for f in figures),
        any(f.approximate for f in figures),
        "; ".join(dict.fromkeys(notes)) or None,
    )


def subtract(gross: Figure, idle: Figure, unit: str) -> Figure:
    """``gross - idle`` with the weaker provenance; unavailable if either is."""
    if gross.value is None:
        return Figure.unavailable(unit, gross.note or "gross energy unavailable")
    if idle.value is None:
        return Figure.unavailable(unit, idle.note or "idle energy unavailable")
    value = gross.value - idle.value
    note = "below the idle baseline" if value < 0 else None
    return Figure(
        value, unit, weakest([gross.provenance, idle.provenance]),
        gross.approximate or idle.approximate, note,
    )


@dataclass(frozen=True)
class DeviceResult:
    """Gross, idle and net energy and mean power of one device over one window."""

    device: str
    kind: str
    name: str
    method: str
    samples: int
    energy_j: Figure
    mean_power_w: Figure
    idle_power_w: Figure
    idle_energy_j: Figure
    net_energy_j: Figure

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready; figures as :meth:`Figure.to_dict`."""
        return {
            "device": self.device,
            "kind": self.kind,
            "name": self.name,
            "method": self.method,
            "samples": self.samples,
            **{key: getattr(self, key).to_dict() for key in _FIGURE_KEYS},
        }

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> DeviceResult:
        """Inverse of :meth:`to_dict`."""
        return cls(
            doc["device"], doc["kind"], doc["name"], doc["method"], int(doc["samples"]),
            *(Figure.from_dict(doc[key]) for key in _FIGURE_KEYS),
        )


_FIGURE_KEYS = ("energy_j", "mean_power_w", "idle_power_w", "idle_energy_j", "net_energy_j")
_FIGURE_UNITS = ("J", "W", "W", "J", "J")


@dataclass(frozen=True)
class TotalResult:
    """Sum over the devices of one kind (or ``all``); ``complete`` is False if any was excluded."""

    kind: str
    devices: tuple[str, ...]
    excluded: tuple[str, ...]
    energy_j: Figure
    mean_power_w: Figure
    idle_power_w: Figure
    idle_energy_j: Figure
    net_energy_j: Figure

    @property
    def complete(self) -> bool:
        """True when this kind has devices and every one of them was measured.

        A kind with no device measured here (no GPU) is not complete: its figures are
        unavailable, and a reader must not take them as a measured zero.
        """
        return bool(self.devices) and not self.excluded

    @classmethod
    def combine(cls, kind: str, devices: Iterable[DeviceResult]) -> TotalResult:
        """Sum over the devices whose energy is available; the others are listed as excluded."""
        devices = list(devices)
        included = [d for d in devices if d.energy_j.available]
        excluded = [d for d in devices if not d.energy_j.available]
        if not included:
            reason = (
                "; ".join(f"{d.device}: {d.energy_j.note}" for d in excluded)
                or f"no {kind} device measured here"
            )
            figures = [Figure.unavailable(u, reason) for u in _FIGURE_UNITS]
        else:
            figures = [
                add_figures([getattr(d, key) for d in included], unit)
                for key, unit in zip(_FIGURE_KEYS, _FIGURE_UNITS, strict=True)
            ]
        return cls(
            kind,
            tuple(d.device for d in included),
            tuple(f"{d.device}: {d.energy_j.note}" for d in excluded),
            *figures,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            "kind": self.kind,
            "devices": list(self.devices),
            "excluded": list(self.excluded),
            "complete": self.complete,
            **{key: getattr(self, key).to_dict() for key in _FIGURE_KEYS},
        }

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> TotalResult:
        """Inverse of :meth:`to_dict`."""
        return cls(
            doc["kind"], tuple(doc["devices"]), tuple(doc["excluded"]),
            *(Figure.from_dict(doc[key]) for key in _FIGURE_KEYS),
        )


@dataclass(frozen=True)
class WindowResult:
    """Everything measured over one window.

    ``totals`` has the keys ``gpu``, ``cpu``, ``dram`` and ``all``; ``utilization`` maps
    ``cpu:all`` (system-wide, %) and each ``gpu:K`` to a figure.
    """

    name: str
    started_at: str  # ISO 8601, UTC
    start_s: float  # seconds since the meter started
    duration_s: float
    devices: tuple[DeviceResult, ...]
    totals: dict[str, TotalResult]
    utilization: dict[str, Figure]
    rate_hz: float
    period_s: float
    idle_baseline: dict[str, Any] | None = None  # {"measured_at", "duration_s"} of the baseline used
    notes: tuple[str, ...] = field(default=())

    def device(self, device: str) -> DeviceResult:
        """The result of one device id, e.g. ``gpu:0``."""
        for result in self.devices:
            if result.device == device:
                return result
        choices = ", ".join(d.device for d in self.devices) or "none"
        raise KeyError(f"no device {device!r} in window {self.name!r}; devices: {choices}")

    @property
    def gpu(self) -> TotalResult:
        """Total over GPUs."""
        return self.totals["gpu"]

    @property
    def cpu(self) -> TotalResult:
        """Total over CPU packages (or the CPU estimate)."""
        return self.totals["cpu"]

    @property
    def total(self) -> TotalResult:
        """Total over every measured device."""
        return self.totals["all"]

    def to_dict(self) -> dict[str, Any]:
        """The ``energy-meter-window`` document (see FORMAT.md)."""
        return {
            "format": WINDOW_FORMAT,
            "version": FORMAT_VERSION,
            "name": self.name,
            "started_at": self.started_at,
            "start_s": self.start_s,
            "duration_s": self.duration_s,
            "sampling": {"rate_hz": self.rate_hz, "period_s": self.period_s},
            "idle_baseline": self.idle_baseline,
            "devices": [d.to_dict() for d in self.devices],
            "totals": {k: v.to_dict() for k, v in self.totals.items()},
            "utilization": {k: v.to_dict() for k, v in self.utilization.items()},
            "notes": list(self.notes),
        }

    def to_json(self, indent: int | None = None) -> str:
        """:meth:`to_dict` as JSON text."""
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> WindowResult:
        """Inverse of :meth:`to_dict`; raises :class:`ResultFormatError` for other documents."""
        check_format(doc, WINDOW_FORMAT)
        try:
            return cls(
                name=doc["name"],
                started_at=doc["started_at"],
                start_s=float(doc["start_s"]),
                duration_s=float(doc["duration_s"]),
                devices=tuple(DeviceResult.from_dict(d) for d in doc["devices"]),
                totals={k: TotalResult.from_dict(v) for k, v in doc["totals"].items()},
                utilization={k: Figure.from_dict(v) for k, v in doc["utilization"].items()},
                rate_hz=float(doc["sampling"]["rate_hz"]),
                period_s=float(doc["sampling"]["period_s"]),
                idle_baseline=doc.get("idle_baseline"),
                notes=tuple(doc.get("notes", ())),
            )
        except (KeyError, TypeError, ValueError) as err:
            raise ResultFormatError(f"malformed {WINDOW_FORMAT} document: {err!r}") from err


def build_totals(devices: Sequence[DeviceResult]) -> dict[str, TotalResult]:
    """Totals per kind (``gpu``, ``cpu``, ``dram``) and over all devices."""
    totals = {
        kind: TotalResult.combine(kind, [d for d in devices if d.kind == kind])
        for kind in CATEGORIES
    }
    totals["all"] = TotalResult.combine("all", devices)
    return totals
