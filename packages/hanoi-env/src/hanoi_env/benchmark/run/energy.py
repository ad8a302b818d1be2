"""Energy of episodes and runs through energy-meter, when it is installed.

hanoi-env does not depend on energy-meter. :func:`open_energy` returns an
:class:`EnergySession` either way; without the package (or with ``--no-energy``) every
figure it returns is ``{"available": false, "reason": ...}``.

An energy summary (the ``energy`` object of a results row or segment) is::

    {"available": true,
     "duration_s": 12.3,
     "total_j": Figure, "net_j": Figure,            # all devices: gross, and minus idle
     "gpu_j": Figure, "cpu_j": Figure,
     "total_power_w": Figure, "gpu_power_w": Figure, "cpu_power_w": Figure,
     "idle_power_w": Figure,                        # of all devices, from the run's baseline
     "devices": ["cpu:all"], "notes": [...]}

where a Figure is energy-meter's ``{"value", "unit", "provenance", "approximate",
"note"}`` (FORMAT.md of energy-meter): provenance ``counter``, ``integrated``,
``estimated`` or ``unavailable``. Gross figures include idle power, as the paper's did.
"""

from __future__ import annotations

import contextlib
from typing import Any

__all__ = ["EnergySession", "energy_unavailable", "open_energy", "summarise_window"]


def energy_unavailable(reason: str) -> dict[str, Any]:
    """The energy object of a row whose energy was not measured."""
    return {"available": False, "reason": reason}


def summarise_window(result: Any) -> dict[str, Any]:
    """The compact energy object of an energy-meter ``WindowResult``."""
    total, gpu, cpu = result.total, result.gpu, result.cpu
    return {
        "available": total.energy_j.available,
        "duration_s": result.duration_s,
        "total_j": total.energy_j.to_dict(),
        "net_j": total.net_energy_j.to_dict(),
        "gpu_j": gpu.energy_j.to_dict(),
        "cpu_j": cpu.energy_j.to_dict(),
        "total_power_w": total.mean_power_w.to_dict(),
        "gpu_power_w": gpu.mean_power_w.to_dict(),
        "cpu_power_w": cpu.mean_power_w.to_dict(),
        "idle_power_w": total.idle_power_w.to_dict(),
        "devices": list(total.devices),
        "notes": list(result.notes),
        **({} if total.energy_j.available else {"reason": total.energy_j.note}),
    }


class EnergySession:
    """One energy-meter meter for a whole ``hanoi-bench`` run (idle measured once).

    ``available`` is False (and ``reason`` says why) when energy-meter is missing,
    disabled, or failed to start.
    """

    def __init__(self, meter: Any | None, reason: str | None) -> None:
        self._meter = meter
        self.reason = reason
        self.idle: dict[str, Any] | None = None

    @property
    def available(self) -> bool:
        return self._meter is not None

    def measure_idle(self, seconds: float) -> None:
        """Measure the idle baseline (run nothing meanwhile); ``seconds <= 0`` skips it."""
        if self._meter is None or seconds <= 0:
            return
        self.idle = self._meter.measure_idle(seconds).to_dict()

    def begin(self, name: str) -> None:
        if self._meter is not None:
            self._meter.begin(name)

    def end(self, name: str) -> dict[str, Any]:
        """Close window ``name``: its compact energy object."""
        if self._meter is None:
            return energy_unavailable(self.reason or "energy not measured")
        return summarise_window(self._meter.end(name))

    def end_raw(self, name: str) -> Any:
        """Close window ``name``: energy-meter's WindowResult (None when unavailable)."""
        return None if self._meter is None else self._meter.end(name)

    def power_trace(self, start_s: float, end_s: float) -> dict[str, dict[str, list[float]]]:
        """Per-device power over ``[start_s, end_s]`` (seconds since the meter started)."""
        if self._meter is None:
            return {}
        out = {}
        for device, trace in self._meter.power_trace().items():
            pairs = [(t, p) for t, p in zip(trace["t"], trace["power_w"], strict=True) if start_s <= t <= end_s]
            if pairs:
                out[device] = {"t": [round(t - start_s, 3) for t, _ in pairs],
                               "power_w": [round(p, 3) for _, p in pairs]}
        return out

    def close(self) -> None:
        if self._meter is not None and self._meter.running:
            with contextlib.suppress(Exception):
                self._meter.stop()

    def __enter__(self) -> EnergySession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_energy(enabled: bool = True, rate_hz: float = 10.0) -> EnergySession:
    """A started :class:`EnergySession` (or an unavailable one, with the reason)."""
    if not enabled:
        return EnergySession(None, "energy measurement disabled (--no-energy)")
    try:
        from energy_meter import EnergyMeter
    except ImportError as err:
        return EnergySession(None, f"energy-meter is not installed (pip install energy-meter): {err}")
    try:
        meter = EnergyMeter(rate_hz=rate_hz)
        meter.start()
    except Exception as err:  # no source at all, bad permissions: run without energy
        return EnergySession(None, f"energy-meter could not start: {type(err).__name__}: {err}")
    return EnergySession(meter, None)
