"""Sampler thread, rate validation, read failures; trace bookkeeping."""

from __future__ import annotations

import itertools
import time

import pytest
from em_fakes import SyntheticCounter, SyntheticPower

from energy_meter import ConfigError, EnergyMeter
from energy_meter.errors import CounterDiscontinuity, SourceReadError
from energy_meter.provenance import Provenance
from energy_meter.sampler import MAX_CONSECUTIVE_ERRORS, Sampler, validate_rate
from energy_meter.sources.base import Quantity, Reading, Source, SourceInfo
from energy_meter.trace import Trace


@pytest.mark.parametrize("rate", [0, -1, -0.5, float("nan"), float("inf"), "10", None, True])
def test_bad_sampling_rates_are_rejected(rate):
    with pytest.raises(ConfigError, match="sampling rate must be"):
        validate_rate(rate)
    with pytest.raises(ConfigError, match="sampling rate must be"):
        EnergyMeter(rate_hz=rate, gpus="none", cpu="none")


def test_thread_samples_at_the_configured_rate_with_monotonic_times():
    source = SyntheticPower(lambda t: 1.0, time.monotonic)
    sampler = Sampler([source], rate_hz=100)
    sampler.start()
    time.sleep(0.5)
    sampler.stop()
    times = list(sampler.traces[source.info.id].times)
    assert all(b >= a for a, b in itertools.pairwise(times))
    # 100 Hz for 0.5 s: about 50 ticks; generous bounds for a loaded 2-core machine
    assert 20 <= sampler.ticks <= 55
    assert len(times) == sampler.ticks + 2  # + first and last reads


class Flaky(Source):
    """Fails on the reads listed (1-based), else returns the read count."""

    def __init__(self, fail: set[int], jump_at: int | None = None) -> None:
        self.fail, self.jump_at, self.n = fail, jump_at, 0
        self.info = SourceInfo("cpu:7", "cpu", Quantity.ENERGY, Reading.COUNTER,
                               Provenance.COUNTER, "flaky", "test", "J")

    def read(self) -> float:
        self.n += 1
        if self.n in self.fail:
            raise SourceReadError(f"read {self.n} failed")
        if self.n == self.jump_at:
            raise CounterDiscontinuity("jumped", 0.0)
        return float(self.n)


def test_source_is_dropped_after_consecutive_failures(clock):
    flaky = Flaky(fail={2, 4, 5, 6})
    sampler = Sampler([flaky], rate_hz=1, clock=clock)
    trace = sampler.traces[flaky.info.id]
    for _ in range(8):
        clock.advance(1.0)
        sampler.sample()
    assert list(trace.values) == [1.0, 3.0]
    assert trace.dropped is not None
    assert f"dropped after {MAX_CONSECUTIVE_ERRORS} failed reads" in trace.dropped[1]
    assert trace.errors_between(0, 1e9) == 4
    assert trace.error_messages["SourceReadError: read 2 failed"] == 1
    assert flaky.n == 6  # not read any more once dropped


def test_counter_discontinuity_becomes_a_break(clock):
    flaky = Flaky(fail=set(), jump_at=3)
    sampler = Sampler([flaky], rate_hz=1, clock=clock)
    for _ in range(4):
        clock.advance(1.0)
        sampler.sample()
    trace = sampler.traces[flaky.info.id]
    assert trace.break_between(1001.5, 1003.0) == "jumped"
    assert trace.break_between(1003.0, 1004.0) is None


def test_update_period_is_only_observed_when_the_counter_stands_still():
    info = SourceInfo("gpu:0", "gpu", Quantity.ENERGY, Reading.COUNTER, Provenance.COUNTER,
                      "c", "c", "J", update_period_s=0.5)
    moving = Trace(info)
    for k in range(20):
        moving.append(k * 0.1, float(k))
    assert moving.observed_update_period() is None
    assert moving.resolution().period_s == 0.5 and moving.resolution().how == "nominal"
    stepping = Trace(info)
    for k in range(40):
        stepping.append(k * 0.05, float(k // 4))  # changes every 0.2 s
    assert stepping.observed_update_period() == pytest.approx(0.2)
    assert stepping.resolution().how == "observed"


def test_probe_measures_the_update_period_of_an_unknown_counter(clock):
    """A counter stepping every 20 ms; the probe's sleeps move the test clock."""
    counter = SyntheticCounter(lambda t: 40.0 * t, clock, step_s=0.02)
    sampler = Sampler([counter], rate_hz=10, clock=clock)
    found = sampler.probe_update_periods(0.5, sleep=clock.advance)
    assert found == {"cpu:9/energy": pytest.approx(0.02)}
    trace = sampler.traces["cpu:9/energy"]
    assert trace.resolution().how == "probed" and clock.t - 1000.0 < 0.2  # stopped early
    assert len(trace) >= 6


def test_probe_on_the_real_clock_and_with_a_frozen_clock(clock):
    counter = SyntheticCounter(lambda t: 40.0 * t, time.monotonic, step_s=0.01)
    meter = EnergyMeter(discover_devices=False, sources=[counter], rate_hz=10)
    started = time.monotonic()
    with meter:
        pass
    assert time.monotonic() - started < 0.6
    assert meter.sampler.traces["cpu:9/energy"].probed_period == pytest.approx(0.01, abs=0.006)
    frozen = Sampler([SyntheticCounter(lambda t: t, clock)], rate_hz=10, clock=clock)
    started = time.monotonic()
    assert frozen.probe_update_periods(0.5) == {}
    assert time.monotonic() - started < 0.1  # gave up at once: the clock does not move
