"""NVML source with a FAKE NVML module (this machine has no GPU)."""

from __future__ import annotations

import math

import pytest
from em_fakes import (
    DRIVER_NOT_LOADED,
    FUNCTION_NOT_FOUND,
    LIBRARY_NOT_FOUND,
    NO_PERMISSION,
    FakeGpu,
    FakeNvml,
)

from energy_meter import EnergyMeter, Provenance, UnknownDeviceError
from energy_meter.sources.nvml import (
    MIG_NOTE,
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


def test_mig_enabled_gpu_is_measured_whole_and_says_so(clock):
    gpus = [FakeGpu(uuid="GPU-aaaa", mig=True), FakeGpu(uuid="GPU-bbbb", mig=None)]
    found = discover_nvml(nvml=FakeNvml(gpus, clock), environ={})
    assert list(_energy_sources(found)) == ["gpu:0", "gpu:1"]
    assert found.unavailable == []
    mig = _energy_sources(found)["gpu:0"]
    assert MIG_NOTE in mig.info.notes and "all its MIG instances" in MIG_NOTE
    assert f"gpu:0: {MIG_NOTE}" in found.notes
    assert MIG_NOTE not in _energy_sources(found)["gpu:1"].info.notes


def test_mig_slices_measure_their_physical_gpu_once(clock):
    gpus = [FakeGpu(uuid="GPU-aaaa", mig=True, mig_slices=("MIG-1111", "MIG-2222")),
            FakeGpu(uuid="GPU-bbbb", mig=None)]
    env = {"CUDA_VISIBLE_DEVICES": "MIG-1111,MIG-2222"}
    found = discover_nvml(nvml=FakeNvml(gpus, clock), environ=env)
    (source,) = _energy_sources(found).values()
    assert source.info.device == "gpu:0" and source.info.serial == "GPU-aaaa"
    assert any("MIG slice MIG-1111 of NVML GPU 0" in n for n in source.info.notes)
    (second,) = found.unavailable
    assert second.device == "gpu:1" and not second.affects_totals
    assert "same physical GPU as gpu:0" in second.reason
    # a slice NVML cannot place is unavailable, with the reason
    found = discover_nvml(nvml=FakeNvml(gpus, clock), environ={"CUDA_VISIBLE_DEVICES": "MIG-9999"})
    assert found.unavailable[0].reason == MIG_REASON and found.unavailable[0].affects_totals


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
    # GPUs named by UUID have one order only: no CUDA_DEVICE_ORDER note
    by_uuid = discover_nvml(nvml=FakeNvml(gpus, clock), environ={"CUDA_VISIBLE_DEVICES": "GPU-b,GPU-a"})
    assert [s.info.serial for s in _energy_sources(by_uuid).values()] == ["GPU-b", "GPU-a"]
    assert not any("CUDA_DEVICE_ORDER" in n for n in by_uuid.notes)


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


# ------------------------------------------------------------------ NVML errors at discovery
@pytest.mark.parametrize("call", ["nvmlDeviceGetHandleByIndex", "nvmlDeviceGetUUID", "nvmlDeviceGetName"])
@pytest.mark.parametrize("code", [NO_PERMISSION, FUNCTION_NOT_FOUND])
def test_one_inaccessible_gpu_does_not_stop_discovery(clock, call, code):
    """A permission-restricted GPU (FAKE NVML failing on one call): the others, and the CPU, go on."""
    locked = FakeGpu(uuid="GPU-lock", fail_calls={call: code})
    nvml = FakeNvml([FakeGpu(uuid="GPU-open"), locked], clock)
    found = discover_nvml(nvml=nvml, environ={"CUDA_DEVICE_ORDER": "PCI_BUS_ID"})
    sources = _energy_sources(found)
    assert "gpu:0" in sources
    message = "Insufficient Permissions" if code == NO_PERMISSION else "Function Not Found"
    if call == "nvmlDeviceGetHandleByIndex":
        (entry,) = found.unavailable
        assert entry.device == "gpu:1" and entry.affects_totals
        assert f"NVML cannot open this GPU: nvmlDeviceGetHandleByIndex failed: {message}" in entry.reason
        assert "CUDA_VISIBLE_DEVICES" in entry.fix
    else:  # the GPU can still be read; what could not be learnt is in its name
        assert "gpu:1" in sources
        assert f"{call} failed: {message}" in sources["gpu:1"].info.name
    meter = EnergyMeter(nvml=FakeNvml([FakeGpu(uuid="GPU-open"), locked], clock), cpu="estimate",
                        rate_hz=0.01, clock=clock)
    with meter:
        meter.begin("w")
        clock.advance(1.0)
        result = meter.end("w")
    assert result.device("gpu:0").energy_j.value == pytest.approx(100.0)
    assert result.device("cpu:all").energy_j.provenance is Provenance.ESTIMATED


def test_gpu_count_failure_is_reported_and_the_cpu_still_measured(clock):
    nvml = FakeNvml([FakeGpu()], clock, fail={"nvmlDeviceGetCount": NO_PERMISSION})
    found = discover_nvml(nvml=nvml, environ={})
    (entry,) = found.unavailable
    assert "cannot count GPUs: nvmlDeviceGetCount failed: Insufficient Permissions" in entry.reason
    meter = EnergyMeter(nvml=FakeNvml([FakeGpu()], clock, fail={"nvmlDeviceGetCount": NO_PERMISSION}),
                        cpu="estimate", rate_hz=0.01, clock=clock)
    with meter:
        result = meter.snapshot()
    assert result.device("cpu:all").energy_j.available
    assert not result.gpu.complete


def test_old_driver_without_the_energy_counter_falls_back_to_power(clock):
    gpu = FakeGpu(fail_calls={"nvmlDeviceGetTotalEnergyConsumption": FUNCTION_NOT_FOUND})
    source = _energy_sources(discover_nvml(nvml=FakeNvml([gpu], clock), environ={}))["gpu:0"]
    assert isinstance(source, NvmlPower)
    assert "Function Not Found" in source.info.notes[0]
    # an nvidia-ml-py so old that the functions do not exist at all
    old = FakeNvml([FakeGpu()], clock, missing=frozenset(
        {"nvmlDeviceGetTotalEnergyConsumption", "nvmlDeviceGetMigMode", "nvmlDeviceGetArchitecture"}))
    source = _energy_sources(discover_nvml(nvml=old, environ={}))["gpu:0"]
    assert isinstance(source, NvmlPower) and "is not in this nvidia-ml-py" in source.info.notes[0]


def test_counter_reset_inside_a_window_is_a_reported_break(clock):
    gpu = FakeGpu(uuid="GPU-a")
    meter = EnergyMeter(nvml=FakeNvml([gpu], clock), cpu="none", rate_hz=0.01, clock=clock)
    with meter:
        meter.begin("across")
        clock.advance(1.0)
        meter.sampler.sample()
        gpu.counter_offset_mj = -4_000_000.0  # driver reload: the counter restarts lower
        clock.advance(1.0)
        meter.sampler.sample()
        meter.begin("after")
        clock.advance(1.0)
        after = meter.end("after")
        across = meter.end("across")
    energy = across.device("gpu:0").energy_j
    assert energy.provenance is Provenance.UNAVAILABLE
    assert "went backwards" in energy.note and "reset" in energy.note
    assert after.device("gpu:0").energy_j.value == pytest.approx(100.0)
