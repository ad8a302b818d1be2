"""The idle baseline: mean power per device with nothing running, and its share of a window.

A baseline records what it was measured on (the host, and each device's kind, name and
hardware serial, e.g. the GPU UUID) and how busy the CPUs were meanwhile. A meter uses a
baseline only for the devices it really measured: GPUs are matched by UUID (so a baseline
follows a GPU that ``CUDA_VISIBLE_DEVICES`` renumbered), other devices by id and name, and a
baseline from another host or another device is refused with :class:`BaselineMismatchError`.
A baseline taken while the CPUs were more than :data:`BUSY_CPU_PCT` busy is flagged: its
idle power includes other work, so net energy computed from it is understated.
"""

from __future__ import annotations

import json
import platform
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from energy_meter.errors import BaselineMismatchError, ResultFormatError
from energy_meter.result import FORMAT_VERSION, Figure, WindowResult, check_format
from energy_meter.sources.base import Quantity, SourceInfo

IDLE_FORMAT = "energy-meter-idle"
#: An idle baseline taken above this system-wide CPU utilisation (%) is flagged as busy.
BUSY_CPU_PCT = 10.0


def this_host() -> str:
    """The host name results and baselines record (``platform.node()``)."""
    return platform.node()


def device_identity(info: SourceInfo) -> dict[str, Any]:
    """What identifies the device behind a source: kind, name and serial (GPU UUID)."""
    return {"kind": info.kind, "name": info.name, "serial": info.serial}


@dataclass(frozen=True)
class IdleBaseline:
    """Idle power per device id, measured over ``duration_s`` seconds from ``measured_at``.

    ``utilization`` holds the utilisation figures seen meanwhile (``cpu:all`` is
    system-wide), ``devices`` each device's identity, ``host`` where it was measured;
    ``notes`` are caveats every window using the baseline repeats. Baselines read from
    files written before these were recorded have them empty.
    """

    measured_at: str
    duration_s: float
    power_w: dict[str, Figure]
    utilization: dict[str, Figure] = field(default_factory=dict)
    host: str | None = None
    devices: dict[str, dict[str, Any]] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    @classmethod
    def from_window(
        cls,
        window: WindowResult,
        infos: Iterable[SourceInfo] = (),
        host: str | None = None,
        max_cpu_util_pct: float = BUSY_CPU_PCT,
    ) -> IdleBaseline:
        """The mean power of each device over an idle window, flagged if the CPUs were busy."""
        devices = {i.device: device_identity(i) for i in infos if i.quantity is Quantity.ENERGY}
        baseline = cls(
            window.started_at,
            window.duration_s,
            {d.device: d.mean_power_w for d in window.devices},
            dict(window.utilization),
            this_host() if host is None else host,
            devices,
        )
        reason = baseline.busy_reason(max_cpu_util_pct)
        return baseline if reason is None else replace(baseline, notes=(reason,))

    @property
    def cpu_utilization_pct(self) -> float | None:
        """System-wide CPU utilisation (%) during the baseline, if it was recorded."""
        figure = self.utilization.get("cpu:all")
        return None if figure is None else figure.value

    def busy_reason(self, max_cpu_util_pct: float = BUSY_CPU_PCT) -> str | None:
        """Why this baseline is not idle (CPUs above ``max_cpu_util_pct`` busy), or None."""
        util = self.cpu_utilization_pct
        if util is None or util <= max_cpu_util_pct:
            return None
        return (
            f"idle baseline taken while the CPUs were {util:.1f} % busy (above {max_cpu_util_pct:g} %, "
            "other processes included): its idle power includes that work, so net energy is understated"
        )

    def power(self, device: str) -> Figure:
        """Idle power of ``device`` (unavailable with the reason if it was not measured)."""
        figure = self.power_w.get(device)
        if figure is None:
            return Figure.unavailable("W", f"{device} was not in the idle baseline")
        if not figure.available:
            return Figure.unavailable("W", f"idle power unavailable: {figure.note}")
        return figure

    def matched_to(self, infos: Iterable[SourceInfo], host: str | None = None) -> IdleBaseline:
        """This baseline keyed by the device ids of ``infos`` (the sources measured now).

        GPUs are matched by serial (UUID) wherever both sides know it, other devices by id;
        a device whose id is in the baseline but whose serial or name differs, or a baseline
        from another host, raises :class:`BaselineMismatchError`.
        """
        host = this_host() if host is None else host
        fix = "measure a baseline on this machine: energy-meter idle -o idle.json (or measure_idle())"
        if self.host is not None and self.host != host:
            raise BaselineMismatchError(
                f"the idle baseline was measured on host {self.host!r}, this is {host!r}: {fix}"
            )
        by_serial = {ident.get("serial"): dev for dev, ident in self.devices.items() if ident.get("serial")}
        power: dict[str, Figure] = {}
        devices: dict[str, dict[str, Any]] = {}
        notes = list(self.notes)
        busy = self.busy_reason()
        if busy is not None and not any("% busy" in n for n in notes):
            notes.append(busy)
        index_only: list[str] = []
        for info in infos:
            if info.quantity is not Quantity.ENERGY:
                continue
            source_key = None
            if info.serial and info.serial in by_serial:
                source_key = by_serial[info.serial]
            elif info.device in self.power_w:
                recorded = self.devices.get(info.device)
                if recorded is None:
                    index_only.append(info.device)
                elif recorded.get("serial") and recorded.get("serial") != info.serial:
                    raise BaselineMismatchError(
                        f"{info.device} is {info.name}, but the idle baseline's {info.device} was "
                        f"another device ({recorded.get('name')}): {fix}"
                    )
                elif not recorded.get("serial") and recorded.get("name") != info.name:
                    raise BaselineMismatchError(
                        f"{info.device} is {info.name!r}, but the idle baseline's {info.device} was "
                        f"{recorded.get('name')!r}: {fix}"
                    )
                source_key = info.device
            if source_key is None:
                continue
            power[info.device] = self.power_w[source_key]
            devices[info.device] = self.devices.get(source_key, device_identity(info))
        if index_only:
            notes.append(
                f"idle baseline records no device identities (an older file): "
                f"{', '.join(index_only)} matched by device id only"
            )
        return replace(self, power_w=power, devices=devices, notes=tuple(dict.fromkeys(notes)))

    @property
    def reference(self) -> dict[str, Any]:
        """What a window result records about the baseline it used."""
        return {
            "measured_at": self.measured_at,
            "duration_s": self.duration_s,
            "host": self.host,
            "cpu_utilization_pct": self.cpu_utilization_pct,
        }

    def to_dict(self) -> dict[str, Any]:
        """The ``energy-meter-idle`` document (see FORMAT.md)."""
        return {
            "format": IDLE_FORMAT,
            "version": FORMAT_VERSION,
            "measured_at": self.measured_at,
            "duration_s": self.duration_s,
            "power_w": {k: v.to_dict() for k, v in self.power_w.items()},
            "host": self.host,
            "devices": self.devices,
            "utilization": {k: v.to_dict() for k, v in self.utilization.items()},
            "notes": list(self.notes),
        }

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> IdleBaseline:
        """Inverse of :meth:`to_dict` (``host``, ``devices``, ``utilization`` and ``notes`` optional)."""
        check_format(doc, IDLE_FORMAT)
        try:
            return cls(
                doc["measured_at"],
                float(doc["duration_s"]),
                {k: Figure.from_dict(v) for k, v in doc["power_w"].items()},
                {k: Figure.from_dict(v) for k, v in (doc.get("utilization") or {}).items()},
                doc.get("host"),
                {k: dict(v) for k, v in (doc.get("devices") or {}).items()},
                tuple(doc.get("notes") or ()),
            )
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            raise ResultFormatError(f"malformed {IDLE_FORMAT} document: {err!r}") from err

    @classmethod
    def load(cls, path: Path | str) -> IdleBaseline:
        """Read a baseline written by ``energy-meter idle --output`` or :meth:`to_dict`."""
        try:
            doc = json.loads(Path(path).read_text())
        except OSError as err:
            raise ResultFormatError(f"cannot read idle baseline {path}: {err.strerror}") from err
        except json.JSONDecodeError as err:
            raise ResultFormatError(f"idle baseline {path} is not JSON: {err}") from err
        return cls.from_dict(doc)
