"""NVML source with a FAKE NVML module (this machine has no GPU)."""

from __future__ import annotations

import math

import pytest
from em_fakes import DRIVER_NOT_LOADED, LIBRARY_NOT_FOUND, FakeGpu, FakeNvml

from energy_meter import EnergyMeter, Provenance, UnknownDeviceError
from energy_meter.sources.nvml import (
    MIG_REASON,
    NvmlEnergyCounter,
    NvmlPower,
    discover_nvml,
    visible_gpus,
)


def _energy_sources(found):
    return {s.info.device: s for s in found.sources if s.info.quantity == "energy"}


def test_counter_gpu_uses_the_total_energy_counter(clock):
    nvml = FakeNvml([FakeGpu()], clock)
    found = discover_nvml(nvml=nvml, environ={})
    source = _energy_sources(found)["gpu:0"]
    assert isinstance(source, NvmlEnergyCounter)
    assert source.info.provenance is Provenance.COUNTER
    assert source.info.name.startswith("NVIDIA FAKE A100 (NVML 0, GPU-aaaaaaaa-0000)")
    clock.advance(2.0)
    assert source.read() == pytest.approx(5000.0 + 200.0)  # J, from mJ
    assert [s.info.quantity for s in found.sources] == ["energy", "utilization"]


def test_power_only_gpu_is_polled_and_integrated(clock):
    nvml = FakeNvml([FakeGpu(has_counter=False, power_w=lambda t: 75.0)], clock)
    source = _energy_sources(discover_nvml(nvml=nvml, environ={}))["gpu:0"]
    assert isinstance(source, NvmlPower)
    assert source.info.provenance is Provenance.INTEGRATED
    assert source.info.update_period_s == 1.0  # Ampere: 1 s averaged power
    assert any("1 s averages" in n for n in source.info.notes)
    assert source.read() == pytest.approx(75.0)


def test_gpu_with_neither_counter_nor_power_is_unavailable(clock):
    nvml = FakeNvml([FakeGpu(has_counter=False, has_power=False)], clock)
    found = discover_nvml(nvml=nvml, environ={})
    assert _energy_sources(found) == {}
    assert "neither the energy counter (Not Supported) nor power" in found.unavailable[0].reason
    assert found.unavailable[0].affects_totals


def test_mig_enabled_gpu_and_mig_slices_are_not_measurable(clock):
    gpus = [FakeGpu(uuid="GPU-aaaa", mig=True), FakeGpu(uuid="GPU-bbbb", mig=None)]
    found = discover_nvml(nvml=FakeNvml(gpus, clock), environ={})
    assert list(_energy_sources(found)) == ["gpu:1"]
    (mig,) = found.unavailable
    assert mig.device == "gpu:0" and mig.reason == MIG_REASON
    assert "nvidia-smi -i 0 -mig 0" in mig.fix

    env = {"CUDA_VISIBLE_DEVICES": "MIG-1234-5678,GPU-bbbb"}
    found = discover_nvml(nvml=FakeNvml(gpus, clock), environ=env)
    assert [u.device for u in found.unavailable] == ["gpu:0"]
    assert "MIG slice MIG-1234-5678" in found.unavailable[0].name
    assert list(_energy_sources(found)) == ["gpu:1"]


@pytest.mark.parametrize(
    ("env", "expected", "note"),
    [
        (None, [0, 1, 2], None),
        ("2,0", [2, 0], None),
        ("GPU-bb", [1], None),
        ("1,7,2", [1], "entry '7' names no GPU"),
        ("0,-1,2", [0], "entry '-1' names no GPU"),
        ("GPU-zz", [], "matches no GPU UUID"),
        ("", [], None),
    ],
)
def test_cuda_visible_devices_is_honoured(env, expected, note):
    visible, notes = visible_gpus(env, ["GPU-aa11", "GPU-bb22", "GPU-cc33"])
    assert [g.nvml_index for g in visible] == expected
    assert [g.cuda_index for g in visible] == list(range(len(expected)))
    if note:
        assert note in notes[0]
    else:
        assert notes == []


def test_gpu_ids_follow_cuda_numbering(clock):
    gpus = [FakeGpu(name="A", uuid="GPU-a"), FakeGpu(name="B", uuid="GPU-b")]
    found = discover_nvml(nvml=FakeNvml(gpus, clock), environ={"CUDA_VISIBLE_DEVICES": "1"})
    (source,) = _energy_sources(found).values()
    assert source.info.device == "gpu:0" and source.info.name.startswith("B (NVML 1")
    found = discover_nvml(nvml=FakeNvml(gpus, clock), environ={})
    assert any("CUDA_DEVICE_ORDER" in n for n in found.notes)


def test_unknown_device_index_is_a_clear_error(clock):
    nvml = FakeNvml([FakeGpu(uuid="GPU-a"), FakeGpu(uuid="GPU-b")], clock)
    with pytest.raises(UnknownDeviceError, match=r"unknown GPU index 2: valid choices are 0, 1"):
        discover_nvml([2], nvml=nvml, environ={})
    assert nvml.shutdowns == 1
    with pytest.raises(UnknownDeviceError, match=r"valid choices are none \(no GPU is visible\)"):
        discover_nvml([0], nvml=FakeNvml([FakeGpu()], clock), environ={"CUDA_VISIBLE_DEVICES": ""})
    with pytest.raises(UnknownDeviceError, match="no GPU can be opened here"):
        discover_nvml([0], nvml=FakeNvml([], clock, init_error=LIBRARY_NOT_FOUND), environ={})
    found = discover_nvml([1], nvml=FakeNvml([FakeGpu(uuid="GPU-a"), FakeGpu(uuid="GPU-b")], clock),
                          environ={})
    assert list(_energy_sources(found)) == ["gpu:1"]


@pytest.mark.parametrize("code", [LIBRARY_NOT_FOUND, DRIVER_NOT_LOADED])
def test_no_driver_is_reported_and_does_not_make_totals_incomplete(clock, code):
    nvml = FakeNvml([], clock, init_error=code)
    found = discover_nvml(nvml=nvml, environ={})
    (entry,) = found.unavailable
    assert entry.device == "gpu" and "no NVIDIA driver here" in entry.reason
    assert not entry.affects_totals
    meter = EnergyMeter(nvml=nvml, cpu="estimate", rate_hz=0.01, clock=clock)
    with meter:
        meter.begin("w")
        clock.advance(1.0)
        result = meter.end("w")
    assert result.total.complete
    assert result.gpu.energy_j.provenance is Provenance.UNAVAILABLE
    assert any("gpu not measured: NVML could not start" in n for n in result.notes)


def test_counter_and_power_gpus_in_one_window(clock):
    gpus = [
        FakeGpu(uuid="GPU-a", power_w=lambda t: 200.0),
        FakeGpu(uuid="GPU-b", has_counter=False, power_w=lambda t: 50.0, arch=6),
    ]
    nvml = FakeNvml(gpus, clock)
    meter = EnergyMeter(nvml=nvml, cpu="none", rate_hz=0.01, clock=clock)
    with meter:
        meter.begin("w")
        for _ in range(10):
            clock.advance(0.1)
            meter.sampler.sample()
        result = meter.end("w")
    a, b = result.device("gpu:0"), result.device("gpu:1")
    assert a.energy_j.value == pytest.approx(200.0, rel=1e-6)
    assert a.energy_j.provenance is Provenance.COUNTER
    assert b.energy_j.value == pytest.approx(50.0)
    assert b.energy_j.provenance is Provenance.INTEGRATED and not b.energy_j.approximate
    assert result.gpu.energy_j.value == pytest.approx(250.0)
    assert result.gpu.energy_j.provenance is Provenance.INTEGRATED  # the weaker of the two
    assert result.utilization["gpu:0"].value == pytest.approx(40.0)
    assert nvml.shutdowns == 1


def test_nvml_error_mid_run_drops_the_gpu_and_says_why(clock):
    gpu = FakeGpu(uuid="GPU-a", lost_after=6)
    nvml = FakeNvml([gpu], clock)
    meter = EnergyMeter(nvml=nvml, cpu="estimate", rate_hz=0.01, clock=clock)
    with meter:
        meter.begin("before")
        clock.advance(1.0)
        before = meter.end("before")  # reads 1-4: discovery probe, start, begin, end
        meter.begin("during")
        for _ in range(5):
            clock.advance(0.5)
            meter.sampler.sample()
        during = meter.end("during")
    assert before.device("gpu:0").energy_j.value == pytest.approx(100.0)
    lost = during.device("gpu:0").energy_j
    assert lost.provenance is Provenance.UNAVAILABLE
    assert "dropped after 3 failed reads in a row" in lost.note and "GPU is lost" in lost.note
    # what was measured before the failure is kept: one good read 0.5 s in, at 100 W
    assert "(until then, 0.5 s into the window: 50 J)" in lost.note
    assert during.device("cpu:all").energy_j.provenance is Provenance.ESTIMATED
    assert not during.total.complete and during.total.excluded[0].startswith("gpu:0:")
    assert meter.result.device("gpu:0").energy_j.provenance is Provenance.UNAVAILABLE


def test_transient_nvml_error_keeps_the_counter_difference(clock):
    gpu = FakeGpu(uuid="GPU-a", fail_reads={5})
    meter = EnergyMeter(nvml=FakeNvml([gpu], clock), cpu="none", rate_hz=0.01, clock=clock)
    with meter:
        meter.begin("w")
        for _ in range(4):
            clock.advance(0.25)
            meter.sampler.sample()
        result = meter.end("w")
    energy = result.device("gpu:0").energy_j
    assert energy.value == pytest.approx(100.0)
    assert energy.provenance is Provenance.COUNTER
    assert "1 failed read(s) in the window; the counter difference is unaffected" in energy.note
    assert math.isclose(result.device("gpu:0").mean_power_w.value, 100.0, rel_tol=1e-6)
