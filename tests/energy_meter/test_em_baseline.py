"""Idle baselines: the CPU utilisation they were taken at, and matching them to devices."""

from __future__ import annotations

import json
import time

import pytest
from em_fakes import FakeGpu, FakeNvml, SyntheticBusy, SyntheticCounter

from energy_meter import BaselineMismatchError, BusyBaselineError, EnergyMeter, IdleBaseline
from energy_meter.idle import BUSY_CPU_PCT


def _meter(busy_fraction, **kwargs):
    clock = time.monotonic  # measure_idle sleeps for real
    sources = [SyntheticCounter(lambda t: 8.0 * t, clock, device="cpu:0"),
               SyntheticBusy(busy_fraction, clock)]
    return EnergyMeter(discover_devices=False, sources=sources, rate_hz=50, clock=clock, **kwargs)


def test_baseline_records_the_cpu_utilisation_seen_meanwhile():
    with _meter(0.02) as meter:
        baseline = meter.measure_idle(0.1)
        meter.begin("w")
        result = meter.end("w")
    assert baseline.cpu_utilization_pct == pytest.approx(2.0, abs=0.5)
    assert baseline.busy_reason() is None and baseline.notes == ()
    assert result.idle_baseline["cpu_utilization_pct"] == pytest.approx(2.0, abs=0.5)
    doc = baseline.to_dict()
    assert doc["utilization"]["cpu:all"]["unit"] == "%"
    assert IdleBaseline.from_dict(json.loads(json.dumps(doc))) == baseline


def test_baseline_on_a_busy_machine_is_flagged_in_every_window():
    """`energy-meter idle` once recorded 7.75 W at 99.6 % CPU use from other work, silently."""
    with _meter(0.996) as meter:
        baseline = meter.measure_idle(0.1)
        meter.begin("episode")
        result = meter.end("episode")
    assert baseline.cpu_utilization_pct == pytest.approx(99.6, abs=0.5)
    (reason,) = baseline.notes
    assert f"above {BUSY_CPU_PCT:g} %" in reason and "net energy is understated" in reason
    assert reason in result.notes


def test_busy_baseline_can_be_refused():
    with _meter(0.9) as meter:
        with pytest.raises(BusyBaselineError, match=r"CPUs were 90\.0 % busy") as info:
            meter.measure_idle(0.1, refuse_busy=True)
        assert meter.idle is None  # not used
        assert info.value.baseline.cpu_utilization_pct == pytest.approx(90.0, abs=0.5)
        assert meter.measure_idle(0.05, max_cpu_util_pct=95.0, refuse_busy=True).notes == ()


def _gpu_meter(clock, gpus, monkeypatch, visible=None):
    if visible is None:
        monkeypatch.delenv("CUDA_VISIBLE_DEVICES", raising=False)
    else:
        monkeypatch.setenv("CUDA_VISIBLE_DEVICES", visible)
    return FakeNvml(gpus, clock)


def test_baseline_follows_a_gpu_by_uuid_when_cuda_renumbers_it(monkeypatch):
    clock = time.monotonic
    gpus = [FakeGpu(name="A", uuid="GPU-a", power_w=lambda t: 50.0),
            FakeGpu(name="B", uuid="GPU-b", power_w=lambda t: 90.0)]
    with EnergyMeter(nvml=_gpu_meter(clock, gpus, monkeypatch), cpu="none", rate_hz=50) as meter:
        baseline = meter.measure_idle(0.1)
    assert baseline.devices["gpu:1"]["serial"] == "GPU-b"
    assert baseline.power("gpu:0").value == pytest.approx(50.0, rel=1e-3)
    # the next run sees only GPU-b, as cuda:0: its baseline is GPU-b's, not gpu:0's
    nvml = _gpu_meter(clock, gpus, monkeypatch, visible="1")
    meter = EnergyMeter(nvml=nvml, cpu="none", rate_hz=50, idle=IdleBaseline.from_dict(baseline.to_dict()))
    assert meter.idle.power("gpu:0").value == pytest.approx(90.0, rel=1e-3)
    meter.discovery.close()


def test_baseline_from_another_gpu_or_host_is_refused(monkeypatch):
    clock = time.monotonic
    with EnergyMeter(nvml=_gpu_meter(clock, [FakeGpu(uuid="GPU-a")], monkeypatch), cpu="none",
                     rate_hz=50) as meter:
        baseline = meter.measure_idle(0.05)
    other = _gpu_meter(clock, [FakeGpu(uuid="GPU-z", name="NVIDIA FAKE H100")], monkeypatch)
    with pytest.raises(BaselineMismatchError, match=r"gpu:0 is NVIDIA FAKE H100.*another device"):
        EnergyMeter(nvml=other, cpu="none", idle=baseline)
    assert other.shutdowns == 1  # NVML released
    elsewhere = IdleBaseline.from_dict({**baseline.to_dict(), "host": "some-other-host"})
    with pytest.raises(BaselineMismatchError, match="measured on host 'some-other-host'"):
        EnergyMeter(nvml=_gpu_meter(clock, [FakeGpu(uuid="GPU-a")], monkeypatch), cpu="none",
                    idle=elsewhere)


def test_cpu_devices_are_matched_by_name_and_old_files_by_id_with_a_note(clock):
    source = SyntheticCounter(lambda t: 8.0 * t, clock, device="cpu:0")
    recorded = {"format": "energy-meter-idle", "version": 1, "measured_at": "x", "duration_s": 1.0,
                "power_w": {"cpu:0": {"value": 5.0, "unit": "W", "provenance": "counter"}}}
    old = IdleBaseline.from_dict(recorded)  # written before identities were recorded
    meter = EnergyMeter(discover_devices=False, sources=[source], idle=old, clock=clock, rate_hz=0.01)
    assert meter.idle.power("cpu:0").value == 5.0
    assert any("matched by device id only" in n for n in meter.idle.notes)
    renamed = IdleBaseline.from_dict({**recorded, "devices": {
        "cpu:0": {"kind": "cpu", "name": "RAPL package-0 (intel-rapl:0)", "serial": None}}})
    with pytest.raises(BaselineMismatchError, match="'synthetic counter', but the idle baseline's cpu:0"):
        EnergyMeter(discover_devices=False, sources=[source], idle=renamed, clock=clock)
