"""The idle baseline: mean power per device with nothing running, and its share of a window."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from energy_meter.errors import ResultFormatError
from energy_meter.result import FORMAT_VERSION, Figure, WindowResult, check_format

IDLE_FORMAT = "energy-meter-idle"


@dataclass(frozen=True)
class IdleBaseline:
    """Idle power per device id, measured over ``duration_s`` seconds from ``measured_at``."""

    measured_at: str
    duration_s: float
    power_w: dict[str, Figure]

    @classmethod
    def from_window(cls, window: WindowResult) -> IdleBaseline:
        """The mean power of each device over an idle window."""
        return cls(
            window.started_at,
            window.duration_s,
            {d.device: d.mean_power_w for d in window.devices},
        )

    def power(self, device: str) -> Figure:
        """Idle power of ``device`` (unavailable with the reason if it was not measured)."""
        figure = self.power_w.get(device)
        if figure is None:
            return Figure.unavailable("W", f"{device} was not in the idle baseline")
        if not figure.available:
            return Figure.unavailable("W", f"idle power unavailable: {figure.note}")
        return figure

    @property
    def reference(self) -> dict[str, Any]:
        """What a window result records about the baseline it used."""
        return {"measured_at": self.measured_at, "duration_s": self.duration_s}

    def to_dict(self) -> dict[str, Any]:
        """The ``energy-meter-idle`` document (see FORMAT.md)."""
        return {
            "format": IDLE_FORMAT,
            "version": FORMAT_VERSION,
            "measured_at": self.measured_at,
            "duration_s": self.duration_s,
            "power_w": {k: v.to_dict() for k, v in self.power_w.items()},
        }

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> IdleBaseline:
        """Inverse of :meth:`to_dict`."""
        check_format(doc, IDLE_FORMAT)
        try:
            return cls(
                doc["measured_at"],
                float(doc["duration_s"]),
                {k: Figure.from_dict(v) for k, v in doc["power_w"].items()},
            )
        except (KeyError, TypeError, ValueError) as err:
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
