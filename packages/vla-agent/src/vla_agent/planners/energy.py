"""Per-query energy of a local model through energy-meter, when it is installed.

vla-agent does not depend on energy-meter and does not import it at module level (the
packages compose through files and commands; tests/integration/test_package_boundaries.py).
One query is a window far shorter than a whole command, and ``energy-meter run`` measures
whole commands only, so this one module loads energy-meter's Python API by name, at run
time, when ``vla-agent plan --energy auto|on`` asks for it: an ``EnergyMeter`` started once
for the run (optionally after an idle baseline), and one window per query around the
model's generation. Each window's document (energy-meter's FORMAT.md, ``to_dict()``) goes
into the query's plans row as ``energy``; ``hanoi-bench plans`` turns those into Table IV.

Figures are gross (idle included, as the paper's) and whole-device (NVML GPUs, RAPL or
the labelled CPU estimate); see energy-meter's README for what a machine without RAPL or
GPU measures.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
from typing import Any

from vla_agent.planners.errors import BackendConfigError

__all__ = ["ENERGY_MODES", "QueryMeter", "open_meter"]

ENERGY_MODES = ("auto", "on", "off")


class QueryMeter:
    """An energy-meter ``EnergyMeter`` for one run: :meth:`begin`/:meth:`end` per query."""

    def __init__(self, meter: Any) -> None:
        self._meter = meter

    @property
    def description(self) -> str:
        infos = [s.info for s in self._meter.discovery.sources]
        return ", ".join(dict.fromkeys(f"{i.device} ({i.kind})" for i in infos)) or "no devices"

    def measure_idle(self, seconds: float) -> None:
        self._meter.measure_idle(seconds)

    def begin(self, name: str) -> None:
        self._meter.begin(name)

    def end(self, name: str) -> dict[str, Any]:
        return self._meter.end(name).to_dict()

    def discard(self, name: str) -> None:
        with contextlib.suppress(Exception):  # a window that failed to open: nothing to close
            self._meter.end(name)

    def close(self) -> None:
        if self._meter.running:
            self._meter.stop()


def open_meter(mode: str, local: bool, rate_hz: float = 10.0) -> tuple[QueryMeter | None, str]:
    """A started meter, or None with the reason (``mode`` on: an error when it cannot measure)."""
    if mode not in ENERGY_MODES:
        raise BackendConfigError(f"unknown --energy {mode!r}; valid values are {list(ENERGY_MODES)}")
    if mode == "off":
        return None, "not measured (--energy off)"
    if not local:
        if mode == "on":
            raise BackendConfigError("--energy on measures this machine: it needs a local backend (transformers); "
                                     "a remote API's hardware is not measurable from here")
        return None, "not measured (the model runs on a remote server)"
    if importlib.util.find_spec("energy_meter") is None:
        if mode == "on":
            raise BackendConfigError("--energy on needs energy-meter: pip install energy-meter")
        return None, "not measured (energy-meter is not installed)"
    meter = importlib.import_module("energy_meter").EnergyMeter(rate_hz=rate_hz)
    meter.start()
    qm = QueryMeter(meter)
    return qm, f"energy-meter: {qm.description}"
