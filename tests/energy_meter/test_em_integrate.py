"""Integration accuracy against analytic power curves, and the short-window approximation."""

from __future__ import annotations

import math
import random

import pytest
from em_fakes import SyntheticCounter, SyntheticPower

from energy_meter import EnergyMeter, Provenance
from energy_meter.integrate import cumulative_trapezoid, interpolate, trapezoid
from energy_meter.provenance import weakest
from energy_meter.sources.base import Quantity, Reading, SourceInfo
from energy_meter.trace import Trace


def _samples(power, t0, t1, rate, jitter=0.0, seed=0):
    rng = random.Random(seed)
    n = int((t1 - t0) * rate)
    times = [t0] + [t0 + (k + rng.uniform(-jitter, jitter)) / rate for k in range(1, n)] + [t1]
    return times, [power(t) for t in times]


CURVES = {
    # name: (power(t), exact integral from 0 to T)
    "constant": (lambda t: 25.0, lambda T: 25.0 * T),
    "ramp": (lambda t: 10.0 + 3.0 * t, lambda T: 10.0 * T + 1.5 * T * T),
    "sine": (lambda t: 100 + 80 * math.sin(2 * math.pi * 0.2 * t),
             lambda T: 100 * T + 80 / (2 * math.pi * 0.2) * (1 - math.cos(2 * math.pi * 0.2 * T))),
    "exponential": (lambda t: 50 * math.exp(-t / 3), lambda T: 150 * (1 - math.exp(-T / 3))),
}


def test_trapezoid_is_exact_for_piecewise_linear_power():
    times, values = [0.0, 1.0, 3.0, 4.0], [10.0, 20.0, 0.0, 5.0]
    assert trapezoid(times, values, 0.0, 4.0) == pytest.approx(15 + 20 + 2.5)
    assert trapezoid(times, values, 0.5, 2.0) == pytest.approx((15 + 20) / 2 * 0.5 + (20 + 10) / 2)
    assert interpolate(times, values, 2.0) == pytest.approx(10.0)
    assert cumulative_trapezoid(times, values)[-1] == pytest.approx(37.5)


@pytest.mark.parametrize("name", sorted(CURVES))
def test_trapezoid_error_at_10_hz_is_small(name):
    power, exact = CURVES[name]
    times, values = _samples(power, 0.0, 30.0, rate=10, jitter=0.2)
    measured = trapezoid(times, values, 0.0, 30.0)
    assert measured == pytest.approx(exact(30.0), rel=1e-4)


def test_trace_integral_matches_direct_trapezoid_on_random_windows():
    power, _ = CURVES["sine"]
    times, values = _samples(power, 0.0, 20.0, rate=10, jitter=0.3, seed=1)
    info = SourceInfo("gpu:0", "gpu", Quantity.ENERGY, Reading.GAUGE, Provenance.INTEGRATED,
                      "synthetic", "synthetic", "W")
    trace = Trace(info)
    for t, v in zip(times, values, strict=True):
        trace.append(t, v)
    rng = random.Random(2)
    for _ in range(50):
        a, b = sorted(rng.uniform(0, 20) for _ in range(2))
        direct = trapezoid(times, values, a, b)
        assert trace.cumulative_at(b) - trace.cumulative_at(a) == pytest.approx(direct, abs=1e-9)


def test_meter_window_on_sampled_sine_power(clock):
    power, exact = CURVES["sine"]
    meter = EnergyMeter(discover_devices=False, sources=[SyntheticPower(power, clock)],
                        rate_hz=0.01, clock=clock)
    with meter:
        clock.advance(1.0)
        meter.begin("w")
        for _ in range(100):
            clock.advance(0.1)
            meter.sampler.sample()
        result = meter.end("w")
    energy = result.device("gpu:9").energy_j
    assert energy.provenance is Provenance.INTEGRATED and not energy.approximate
    assert energy.value == pytest.approx(exact(11.0) - exact(1.0), rel=1e-3)


def test_counter_window_is_exact_between_any_two_boundary_reads(clock):
    meter = EnergyMeter(discover_devices=False, rate_hz=0.01, clock=clock,
                        sources=[SyntheticCounter(CURVES["ramp"][1], clock)])
    with meter:
        clock.advance(2.0)
        meter.begin("w")
        clock.advance(0.37)
        result = meter.end("w")
    t0 = 2.0 + 1000.0
    expected = CURVES["ramp"][1](t0 + 0.37) - CURVES["ramp"][1](t0)
    assert result.device("cpu:9").energy_j.value == pytest.approx(expected)


def test_window_shorter_than_the_counter_update_period_is_flagged(clock):
    """A counter that updates every 0.1 s (observed), a 0.03 s window: flagged approximation."""
    counter = SyntheticCounter(lambda t: 40.0 * t, clock, step_s=0.1)  # 40 W, 0.1 s steps
    meter = EnergyMeter(discover_devices=False, sources=[counter], rate_hz=0.01, clock=clock)
    with meter:
        for _ in range(40):  # 25 ms reads: the counter is seen standing still, then jumping
            clock.advance(0.025)
            meter.sampler.sample()
        assert meter.sampler.traces["cpu:9/energy"].observed_update_period() == pytest.approx(0.1)
        clock.advance(0.01)
        meter.begin("short")
        clock.advance(0.03)
        short = meter.end("short")
        meter.begin("medium")
        clock.advance(0.3)
        medium = meter.end("medium")
        meter.begin("long")
        clock.advance(2.0)
        long = meter.end("long")
    energy = short.device("cpu:9").energy_j
    assert energy.approximate and energy.provenance is Provenance.COUNTER
    assert "shorter than the counter's observed update period (0.1 s)" in energy.note
    assert energy.value == pytest.approx(40.0 * 0.03, rel=0.15)  # not 0 J, not a whole step
    medium_energy = medium.device("cpu:9").energy_j
    assert medium_energy.approximate
    assert "spans only 3.0 updates of the counter (observed period 0.1 s)" in medium_energy.note
    assert medium_energy.value == pytest.approx(40.0 * 0.3, rel=0.34)  # the stated bound
    assert not long.device("cpu:9").energy_j.approximate
    assert long.device("cpu:9").energy_j.value == pytest.approx(80.0, rel=0.05)


def test_power_window_shorter_than_the_averaging_period_is_flagged(clock):
    source = SyntheticPower(lambda t: 60.0, clock, update_period_s=1.0)
    meter = EnergyMeter(discover_devices=False, sources=[source], rate_hz=0.01, clock=clock)
    with meter:
        meter.begin("w")
        clock.advance(0.2)
        result = meter.end("w")
    energy = result.device("gpu:9").energy_j
    assert energy.approximate and "averaging period" in energy.note
    assert energy.value == pytest.approx(12.0)


def test_weakest_provenance_orders_labels():
    assert weakest([Provenance.COUNTER, Provenance.INTEGRATED]) is Provenance.INTEGRATED
    assert weakest([Provenance.ESTIMATED, Provenance.COUNTER]) is Provenance.ESTIMATED
    assert weakest([Provenance.UNAVAILABLE, Provenance.COUNTER]) is Provenance.UNAVAILABLE
    assert weakest([]) is Provenance.UNAVAILABLE
