"""energy-meter: what the sampler costs, and how close its energy is to the exact one.

1. Sampler overhead: process CPU time per wall second while the main thread sleeps and
   the sampler runs at 10 Hz and 100 Hz, for (a) the sources this machine really has and
   (b) a FAKE RAPL tree of two sockets with DRAM (4 sysfs counters in a temp dir, read
   through the real RAPL source). Process CPU time with no sampler is subtracted.
2. Integration error: synthetic power curves sampled at 10 and 100 Hz with +-20 % timing
   jitter, integrated by the meter's own code (a window over a gauge source), against the
   analytic energy; and short windows on a counter that updates every 0.1 s.

    python bench/energy_overhead.py            # about 1 minute
    python bench/energy_overhead.py --seconds 3
"""

from __future__ import annotations

import argparse
import math
import platform
import random
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from energy_meter import EnergyMeter
from energy_meter.provenance import Provenance
from energy_meter.sources.base import Quantity, Reading, Source, SourceInfo


# --------------------------------------------------------------------------- overhead
def _cpu_per_second(make_meter: Callable[[], EnergyMeter | None], seconds: float) -> tuple[float, int]:
    """Process CPU seconds per wall second over ``seconds``, and sampler ticks."""
    meter = make_meter()
    if meter is not None:
        meter.start()
    c0, w0 = time.process_time(), time.monotonic()
    time.sleep(seconds)
    c1, w1 = time.process_time(), time.monotonic()
    ticks = 0
    if meter is not None:
        ticks = meter.sampler.ticks
        meter.stop()
    return (c1 - c0) / (w1 - w0), ticks


def _fake_rapl_tree(root: Path) -> Path:
    """FAKE powercap tree: package-0/1 with core and DRAM sub-zones, and psys."""
    for socket in (0, 1):
        for zone, name in ((f"intel-rapl:{socket}", f"package-{socket}"),
                           (f"intel-rapl:{socket}:0", "core"), (f"intel-rapl:{socket}:2", "dram")):
            path = root / zone
            path.mkdir(parents=True)
            (path / "name").write_text(name + "\n")
            (path / "energy_uj").write_text("123456789\n")
            (path / "max_energy_range_uj").write_text("262143328850\n")
    return root


def overhead(seconds: float) -> list[tuple[str, float, float, int]]:
    """Rows of (configuration, rate, % of one core, ticks)."""
    rows = []
    baseline, _ = _cpu_per_second(lambda: None, seconds)
    rows.append(("no sampler (baseline)", 0.0, 100 * baseline, 0))
    with tempfile.TemporaryDirectory() as tmp:
        tree = _fake_rapl_tree(Path(tmp) / "powercap")
        configs = {
            "this machine (CPU estimate + CPU utilisation)": {},
            "FAKE RAPL tree, 2 sockets + DRAM (4 counters) + CPU utilisation": {
                "cpu": "rapl", "gpus": "none", "rapl_root": tree},
        }
        for label, kwargs in configs.items():
            for rate in (10.0, 100.0):
                cpu, ticks = _cpu_per_second(lambda r=rate, k=kwargs: EnergyMeter(rate_hz=r, **k), seconds)
                rows.append((label, rate, 100 * (cpu - baseline), ticks))
    return rows


# --------------------------------------------------------------------------- accuracy
class SimClock:
    """Simulated time, so the synthetic traces need no real waiting."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t

    def advance(self, seconds: float) -> None:
        self.t += seconds


class CurvePower(Source):
    """SYNTHETIC gauge: reads ``power(t)`` on the simulated clock."""

    def __init__(self, power: Callable[[float], float], clock: SimClock) -> None:
        self.power, self.clock = power, clock
        self.info = SourceInfo("gpu:0", "gpu", Quantity.ENERGY, Reading.GAUGE, Provenance.INTEGRATED,
                               "synthetic", "synthetic curve", "W")

    def read(self) -> float:
        return self.power(self.clock())


class SteppedCounter(Source):
    """SYNTHETIC counter: exact energy, updated every ``step_s`` and quantised to 1 mJ (like NVML)."""

    def __init__(self, energy: Callable[[float], float], clock: SimClock, step_s: float) -> None:
        self.energy, self.clock, self.step_s = energy, clock, step_s
        self.info = SourceInfo("gpu:0", "gpu", Quantity.ENERGY, Reading.COUNTER, Provenance.COUNTER,
                               "synthetic", "synthetic counter", "J")

    def read(self) -> float:
        t = math.floor(self.clock() / self.step_s) * self.step_s
        return math.floor(self.energy(t) * 1000.0) / 1000.0


def _square(t: float, base: float, high: float, period: float, duty: float) -> float:
    return base + (high if (t % period) < duty * period else 0.0)


def _square_energy(t: float, base: float, high: float, period: float, duty: float) -> float:
    full, rest = divmod(t, period)
    return base * t + high * (full * duty * period + min(rest, duty * period))


# (name, power(t), energy(t) = integral from 0 to t)
CURVES = [
    ("constant 25 W", lambda t: 25.0, lambda t: 25.0 * t),
    ("ramp 20->200 W", lambda t: 20.0 + 3.0 * t, lambda t: 20.0 * t + 1.5 * t * t),
    ("sine 115+-90 W, 0.2 Hz", lambda t: 115 + 90 * math.sin(0.4 * math.pi * t),
     lambda t: 115 * t + 90 / (0.4 * math.pi) * (1 - math.cos(0.4 * math.pi * t))),
    ("square 25/250 W, 1 Hz", lambda t: _square(t, 25, 225, 1.0, 0.5),
     lambda t: _square_energy(t, 25, 225, 1.0, 0.5)),
    ("bursts 60 W + 250 W for 0.3 s every 2.1 s", lambda t: _square(t, 60, 190, 2.1, 0.3 / 2.1),
     lambda t: _square_energy(t, 60, 190, 2.1, 0.3 / 2.1)),
]


def _integrated_error(power, energy, rate: float, seconds: float, seed: int) -> float:
    clock = SimClock()
    meter = EnergyMeter(discover_devices=False, sources=[CurvePower(power, clock)],
                        rate_hz=1e-6, clock=clock)
    rng = random.Random(seed)
    meter.start()
    clock.t = rng.uniform(0.0, 1.0)
    start = clock.t
    meter.begin("w")
    period = 1.0 / rate
    while clock.t < start + seconds - period:
        clock.t += period * (1 + rng.uniform(-0.2, 0.2))
        meter.sampler.sample()
    clock.t = start + seconds
    result = meter.end("w")
    meter.stop()
    exact = energy(start + seconds) - energy(start)
    return (result.total.energy_j.value - exact) / exact


def accuracy(seconds: float = 60.0, trials: int = 20) -> list[tuple[str, float, float, float]]:
    """Rows of (curve, rate, mean |error| %, max |error| %) over ``trials`` random phases."""
    rows = []
    for name, power, energy in CURVES:
        for rate in (10.0, 100.0):
            errors = [abs(_integrated_error(power, energy, rate, seconds, seed)) for seed in range(trials)]
            rows.append((name, rate, 100 * sum(errors) / trials, 100 * max(errors)))
    return rows


def short_windows(
    energy: Callable[[float], float], trials: int = 200
) -> list[tuple[float, float, float, int]]:
    """Counter updated every 0.1 s, read at 10 Hz: error of windows of various lengths.

    Rows: (window s, mean |error| %, max |error| %, share flagged approximate %).
    """
    rows = []
    for length in (0.02, 0.05, 0.2, 0.5, 1.0, 2.0, 10.0, 100.0):
        errors, flagged = [], 0
        for seed in range(trials):
            rng = random.Random(seed)
            clock = SimClock()
            meter = EnergyMeter(discover_devices=False, rate_hz=1e-6, clock=clock, probe_s=0,
                                sources=[SteppedCounter(energy, clock, 0.1)])
            clock.t = rng.uniform(0.0, 1.0)
            meter.sampler.sample()
            # what start() does on real time: fast reads to learn the update period
            meter.sampler.probe_update_periods(0.5, sleep=clock.advance)
            meter.start()
            for _ in range(30):  # 3 s of 10 Hz reads with jitter
                clock.t += 0.1 * (1 + rng.uniform(-0.2, 0.2))
                meter.sampler.sample()
            clock.t += rng.uniform(0, 0.1)
            meter.begin("w")
            end = clock.t + length
            while clock.t + 0.1 < end:
                clock.t += 0.1 * (1 + rng.uniform(-0.2, 0.2))
                meter.sampler.sample()
            start = end - length
            clock.t = end
            figure = meter.end("w").total.energy_j
            meter.stop()
            exact = energy(end) - energy(start)
            errors.append(abs(figure.value - exact) / exact)
            flagged += figure.approximate
        rows.append((length, 100 * sum(errors) / trials, 100 * max(errors), 100 * flagged / trials))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="wall seconds per overhead run")
    args = parser.parse_args()
    print(f"machine: {platform.node()}, {platform.processor() or platform.machine()}, "
          f"Python {platform.python_version()}")

    print("\n## Sampler CPU cost (process CPU time per wall second, main thread asleep)\n")
    print("| sources | rate | CPU, % of one core | ticks |")
    print("|---|---|---|---|")
    for label, rate, percent, ticks in overhead(args.seconds):
        print(f"| {label} | {rate:g} Hz | {percent:.2f} % | {ticks} |")

    print("\n## Integrated vs exact energy (60 s windows, 20 random phases, +-20 % jitter)\n")
    print("| power curve | rate | mean abs error | max abs error |")
    print("|---|---|---|---|")
    for name, rate, mean, worst in accuracy():
        print(f"| {name} | {rate:g} Hz | {mean:.4f} % | {worst:.4f} % |")

    print("\n## Short windows on a counter updated every 0.1 s (1 mJ steps, 10 Hz reads, "
          "200 random phases)\n")
    print("| power | window | mean abs error | max abs error | flagged approximate |")
    print("|---|---|---|---|---|")
    profiles = [("constant 115 W", lambda t: 115.0 * t), ("square 25/250 W, 1 Hz", CURVES[3][2])]
    for label, energy in profiles:
        for length, mean, worst, flagged in short_windows(energy):
            print(f"| {label} | {length:g} s | {mean:.2f} % | {worst:.2f} % | {flagged:.0f} % |")


if __name__ == "__main__":
    main()
