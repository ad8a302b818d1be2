"""CUDA synchronisation at window boundaries, with a FAKE torch.cuda and a FAKE NVML."""

from __future__ import annotations

import pytest
from em_fakes import FakeCuda, FakeGpu, FakeNvml, FakeTorch

from energy_meter import ConfigError, EnergyMeter


def _meter(clock, cuda, **kwargs):
    nvml = FakeNvml([FakeGpu(uuid="GPU-a", power_w=lambda t: 200.0)], clock)
    return EnergyMeter(nvml=nvml, cpu="none", rate_hz=0.01, clock=clock,
                       cuda_modules={"torch": FakeTorch(cuda)}, **kwargs)


def test_queued_gpu_work_is_counted_in_the_window_that_launched_it(clock):
    cuda = FakeCuda(clock)
    meter = _meter(clock, cuda)
    with meter:
        meter.begin("train-step")
        cuda.queued_s = 1.5  # kernels launched, still running on the GPU when end() is called
        step = meter.end("train-step")
        meter.begin("next")
        clock.advance(0.5)
        following = meter.end("next")
    assert step.device("gpu:0").energy_j.value == pytest.approx(300.0)  # 1.5 s x 200 W
    assert following.device("gpu:0").energy_j.value == pytest.approx(100.0)
    assert cuda.synchronised and set(cuda.synchronised) == {0}
    assert any("CUDA work is synchronised (cuda:0)" in n for n in step.notes)


def test_without_synchronisation_the_work_leaks_into_the_next_window(clock):
    cuda = FakeCuda(clock)
    meter = _meter(clock, cuda, sync_cuda=False)
    with meter:
        meter.begin("train-step")
        cuda.queued_s = 1.5
        step = meter.end("train-step")
    assert step.device("gpu:0").energy_j.value == pytest.approx(0.0)
    assert cuda.synchronised == []


def test_auto_mode_waits_until_pytorch_has_initialised_cuda(clock):
    cuda = FakeCuda(clock, initialised=False)
    meter = _meter(clock, cuda)
    with meter:
        meter.begin("before-cuda")
        meter.end("before-cuda")
        assert cuda.synchronised == []  # no CUDA context: nothing queued, none created
        cuda.initialised = True
        meter.begin("after")
        meter.end("after")
    assert cuda.synchronised


def test_sync_cuda_true_without_torch_cuda_is_a_clear_error(clock):
    nvml = FakeNvml([FakeGpu()], clock)
    with pytest.raises(ConfigError, match="sync_cuda=True needs PyTorch with a CUDA device"):
        EnergyMeter(nvml=nvml, cpu="none", sync_cuda=True, cuda_modules={})
    assert nvml.shutdowns == 1
    with pytest.raises(ConfigError, match="True, False or None"):
        EnergyMeter(nvml=FakeNvml([FakeGpu()], clock), cpu="none", sync_cuda="yes")
