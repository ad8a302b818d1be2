"""The CPU estimate (no RAPL here): power model, TDP table, labelling."""

from __future__ import annotations

import pytest

from energy_meter import ConfigError, EnergyMeter, Provenance
from energy_meter.sources.cpu_estimate import CpuEstimate, CpuPowerModel, resolve_model
from energy_meter.sources.tdp import DEFAULT_WATTS_PER_THREAD, TDP_TABLE, lookup


def test_default_model_is_linear_in_load_above_an_idle_floor():
    model = resolve_model(tdp_w=100.0)
    for load in (0.0, 0.3, 0.5, 1.0):
        assert model.power(load) == pytest.approx(100.0 * (0.1 + 0.9 * load))
    # CodeCarbon's cpu_load mode, max(TDP x load, 0.1 TDP), agrees at idle and full load
    assert model.power(0.0) == pytest.approx(10.0) and model.power(1.0) == pytest.approx(100.0)
    fitted = CpuPowerModel(10.0, 1.0, "fitted", exponent=2.0)  # a user's own curve
    assert fitted.power(0.5) == pytest.approx(1.0 + 9.0 * 0.25) and "x load^2;" in fitted.describe()
    assert model.power(1.7) == model.power(1.0) and model.power(-1) == model.power(0.0)
    assert "given by the user" in model.basis


def test_user_idle_floor_is_used():
    model = resolve_model(tdp_w=20.0, idle_w=2.5)
    assert model.power(0.0) == 2.5 and model.power(1.0) == 20.0


@pytest.mark.parametrize(("tdp", "idle"), [(0, None), (-5, None), (float("nan"), None), (10, 11), (10, -1)])
def test_bad_power_model_values_are_rejected(tdp, idle):
    with pytest.raises(ConfigError, match=r"CPU (TDP|idle power)"):
        CpuPowerModel(tdp, 1.0 if idle is None else idle, "test")


@pytest.mark.parametrize(
    ("model", "expected"),
    [
        ("AMD Ryzen 9 7950X3D 16-Core Processor", "AMD Ryzen 9 7950X3D"),
        ("AMD Ryzen 9 7950X 16-Core Processor", "AMD Ryzen 9 7950X"),
        ("13th Gen Intel(R) Core(TM) i9-13900K", "Intel Core i9-13900K"),
        ("Intel(R) Xeon(R) Gold 6248 CPU @ 2.50GHz", "Intel Xeon Gold 6248"),
        ("Intel(R) Xeon(R) Gold 6248R CPU @ 3.00GHz", None),
        ("AMD EPYC 7763 64-Core Processor", "AMD EPYC 7763"),
        ("Intel(R) Xeon(R) Processor", None),
    ],
)
def test_tdp_table_lookup(model, expected):
    spec = lookup(model)
    assert (spec.model if spec else None) == expected


def test_table_tdp_is_scaled_to_the_usable_cpus():
    model = resolve_model(model_name="AMD EPYC 7763 64-Core Processor", n_cpus=2)
    assert model.tdp_w == pytest.approx(280 * 2 / 128)
    assert "AMD EPYC 7763 280 W x 2/128" in model.basis


def test_unknown_cpu_uses_the_documented_default_per_cpu():
    model = resolve_model(model_name="Some Future CPU", n_cpus=4)
    assert model.tdp_w == pytest.approx(4 * DEFAULT_WATTS_PER_THREAD)
    assert "not in the TDP table" in model.basis
    per_thread = sorted(s.tdp_w / s.threads for s in TDP_TABLE)
    assert per_thread[0] <= DEFAULT_WATTS_PER_THREAD <= per_thread[-1]


def test_estimate_integrates_model_power_at_the_interval_load(clock):
    times = iter([(0.0, 0.0), (1.0, 2.0), (1.0, 4.0), (4.0, 6.0)])  # (busy, total) CPU-seconds
    source = CpuEstimate(resolve_model(tdp_w=10.0), cpus=[0, 1], clock=clock, times=lambda c: next(times))
    clock.advance(1.0)
    assert source.read() == pytest.approx(10 * (0.1 + 0.9 * 0.5))  # load 1/2 for 1 s
    clock.advance(1.0)
    e1 = 10 * (0.1 + 0.9 * 0.5)
    assert source.read() == pytest.approx(e1 + 1.0)  # idle for 1 s
    clock.advance(2.0)
    assert source.read() == pytest.approx(e1 + 1.0 + 2 * 10.0)  # fully busy for 2 s
    assert source.info.provenance is Provenance.ESTIMATED


def test_estimate_is_never_presented_as_measured():
    with EnergyMeter(gpus="none", cpu="estimate", tdp_w=20.0, rate_hz=50) as meter:
        meter.begin("w")
        sum(i * i for i in range(200_000))
        result = meter.end("w")
    cpu = result.device("cpu:all")
    assert cpu.energy_j.provenance is Provenance.ESTIMATED
    assert cpu.mean_power_w.provenance is Provenance.ESTIMATED
    assert result.cpu.energy_j.provenance is Provenance.ESTIMATED
    assert result.total.energy_j.provenance is Provenance.ESTIMATED
    # Between the idle floor and TDP. The sampler stamps each reading at the middle of its
    # read call and the source times its own interval, so over a window of a few ms the two
    # clocks can disagree by a fraction of a percent (CI once saw 1.9974 W): allow 1 %.
    assert 2.0 * 0.99 <= cpu.mean_power_w.value <= 20.0 * 1.01
    assert "CPU figures are estimates from utilisation, not measurements" in result.notes
    assert cpu.method.startswith("estimate from utilisation: P = 2 W + (20 - 2) W x load; TDP")
