"""Live power as a Prometheus text exposition (``energy-meter run --prometheus PORT``).

Needs the ``prometheus`` extra (``pip install 'energy-meter[prometheus]'``, the
prometheus-client library). Serves, on 127.0.0.1 unless told otherwise, ``/metrics`` with

- ``energy_meter_power_watts{device, kind, provenance}``: power over the last sampling
  interval of each device;
- ``energy_meter_energy_joules_total{device, kind, provenance}``: energy since the meter
  started (gross, whole-device).

Values are read from the meter's traces at scrape time: no extra reads of the hardware.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from typing import Any

from energy_meter.meter import EnergyMeter

try:
    from prometheus_client import CollectorRegistry, start_http_server
    from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
    from prometheus_client.registry import Collector
except ImportError as err:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "--prometheus needs prometheus-client: pip install 'energy-meter[prometheus]'"
    ) from err

LABELS = ("device", "kind", "provenance")


class MeterCollector(Collector):
    """Collects the meter's latest power and energy at each scrape."""

    def __init__(self, meter: EnergyMeter) -> None:
        self.meter = meter

    def collect(self) -> Iterator[Any]:
        power = GaugeMetricFamily(
            "energy_meter_power_watts", "Power over the last sampling interval (W)", labels=LABELS
        )
        energy = CounterMetricFamily(
            "energy_meter_energy_joules", "Energy since the meter started (J), whole device",
            labels=LABELS,
        )
        for entry in self.meter.live():
            labels = [entry["device"], entry["kind"], entry["provenance"]]
            power.add_metric(labels, entry["power_w"])
            energy.add_metric(labels, entry["energy_j"])
        yield power
        yield energy


def serve(meter: EnergyMeter, port: int, addr: str = "127.0.0.1") -> tuple[Any, threading.Thread]:
    """Start the exposition server in a daemon thread; returns ``(server, thread)``.

    Stop it with ``server.shutdown()``. ``port=0`` picks a free port
    (``server.server_port`` says which).
    """
    registry = CollectorRegistry()
    registry.register(MeterCollector(meter))
    return start_http_server(port, addr=addr, registry=registry)
