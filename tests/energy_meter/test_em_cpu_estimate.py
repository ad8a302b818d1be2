"""The CPU estimate (no RAPL here): power model, TDP table, labelling."""

from __future__ import annotations

import time

import pytest

from energy_meter import ConfigError, EnergyMeter, Provenance
from energy_meter.sources.cpu_estimate import CpuEstimate, CpuPowerModel, resolve_model
from energy_meter.sources.tdp import DEFAULT_WATTS_PER_THREAD, TDP_TABLE, lookup


def test_default_model_is_linear_in_load_above_an_idle_floor():
    model = resolve_model(tdp_w=100.0)
    for load in (0.0, 0.3, 0.5, 1.0):
        assert model.power(load) == pytest.approx(100.0 * (0.1 + 0.9 * load))
    # CodeCarbon's machine mode, TDP x (0.1 + 0.9 load^3), agrees at idle and full load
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
    assert "is in neither TDP table" in model.basis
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


# ----------------------------------------------------------------- curves and process tracking
def test_cubic_curve_is_codecarbons_machine_mode():
    cubic = resolve_model(tdp_w=100.0, curve="cubic")
    for load in (0.0, 0.25, 0.5, 0.8, 1.0):
        assert cubic.power(load) == pytest.approx(100.0 * (0.1 + 0.9 * load**3))
    assert "x load^3;" in cubic.describe()
    with pytest.raises(ConfigError, match="valid choices are linear, cubic"):
        resolve_model(tdp_w=100.0, curve="quadratic")


def test_process_tracking_counts_only_the_process_trees_share(clock):
    """The machine is fully busy with other work; our process uses a quarter of the CPUs."""
    machine = iter([(0.0, 0.0), (4.0, 4.0)])  # (busy, total) CPU-seconds over 2 CPUs x 2 s
    ours = iter([10.0, 11.0])  # the tree's cumulative CPU seconds: +1 s of 4
    model = resolve_model(tdp_w=10.0)
    source = CpuEstimate(model, cpus=[0, 1], clock=clock, times=lambda c: next(machine),
                         tracking="process", process_times=lambda: next(ours))
    clock.advance(2.0)
    assert source.read() == pytest.approx((10.0 - 1.0) * 0.25 * 2.0)  # (TDP - idle) x share x s
    assert source.info.device == "cpu:process"
    assert "P = (10 - 1) W x process load" in source.info.method
    # machine mode on the same CPU times counts everyone: full TDP
    machine = iter([(0.0, 0.0), (4.0, 4.0)])
    whole = CpuEstimate(model, cpus=[0, 1], clock=clock, times=lambda c: next(machine))
    clock.advance(2.0)
    assert whole.read() == pytest.approx(10.0 * 2.0)
    # a non-linear curve gives the tree its share of the machine's dynamic power
    cubic = resolve_model(tdp_w=10.0, curve="cubic")
    assert cubic.process_power(0.5, 0.25) == pytest.approx((cubic.power(0.5) - 1.0) * 0.5)
    assert cubic.process_power(0.0, 0.0) == 0.0 and cubic.process_power(0.2, 0.9) == pytest.approx(
        cubic.power(0.2) - 1.0)  # the share is clipped to the machine's load


def test_process_time_that_appears_late_is_counted_whole(clock):
    """A descendant reaped between reads shows all its CPU time in one interval, maybe one
    in which the CPUs' clock did not tick: it is attributed, not clipped or dropped."""
    machine = iter([(0.0, 0.0), (2.0, 4.0), (2.0, 4.0), (2.1, 4.2)])  # half busy, then no tick
    ours = iter([0.0, 1.0, 1.8, 2.0])  # +1 s, then +0.8 s reaped in a tickless read, then +0.2
    model = resolve_model(tdp_w=10.0)
    source = CpuEstimate(model, cpus=[0, 1], clock=clock, times=lambda c: next(machine),
                         tracking="process", process_times=lambda: next(ours))
    per_cpu_s = (10.0 - 1.0) / 2  # linear curve: (TDP - idle) per CPU-second of 2 CPUs
    clock.advance(2.0)
    assert source.read() == pytest.approx(1.0 * per_cpu_s)
    clock.advance(0.001)
    assert source.read() == pytest.approx(1.8 * per_cpu_s)  # no tick: still counted
    clock.advance(0.1)
    assert source.read() == pytest.approx(2.0 * per_cpu_s)  # more than the interval's share


def test_process_tree_cpu_time_includes_children():
    import subprocess
    import sys
    import time

    from energy_meter.sources.utilization import ProcessTreeTimes

    tree = ProcessTreeTimes(refresh_s=0.0)  # look for new descendants at every read
    assert tree() == 0.0
    child = subprocess.Popen([sys.executable, "-c",
                              "import time\nt = time.process_time()\nwhile time.process_time() - t < 0.4: pass"])
    deadline = time.monotonic() + 20
    seen = 0.0
    while child.poll() is None and time.monotonic() < deadline:
        seen = tree()
        time.sleep(0.02)
    child.wait()
    assert seen >= 0.2  # the child's busy loop, read while it ran (it may end between reads)
    # a child that starts and ends between two looks at the tree is counted once reaped
    unseen = ProcessTreeTimes(refresh_s=3600.0)
    assert unseen() == 0.0  # the tree is walked now, and not again for an hour
    subprocess.run([sys.executable, "-c", "import time\nt = time.process_time()\n"
                    "while time.process_time() - t < 0.3: pass"], check=True)
    assert unseen() >= 0.25
    # two sources reading in one sampler tick get one value, from one walk of the tree
    reused = ProcessTreeTimes(reuse_s=60.0)
    assert reused() == reused() == 0.0


def test_process_mode_meter_reports_the_tree_share_and_its_utilisation():
    with EnergyMeter(gpus="none", cpu="estimate", tracking="process", tdp_w=20.0, rate_hz=50) as meter:
        meter.begin("w")
        deadline = time.monotonic() + 0.3
        while time.monotonic() < deadline:
            pass
        result = meter.end("w")
    cpu = result.device("cpu:process")
    assert cpu.energy_j.provenance is Provenance.ESTIMATED
    share = result.utilization["cpu:process"].value
    assert 5.0 <= share <= 100.0  # one core of the usable CPUs spun
    assert share <= result.utilization["cpu:all"].value + 5.0
    assert cpu.mean_power_w.value <= 18.0 * 1.05  # at most (TDP - idle): no idle floor


def test_bad_tracking_mode_is_a_clear_error():
    with pytest.raises(ConfigError, match="unknown CPU tracking mode 'user': valid choices are machine, process"):
        EnergyMeter(gpus="none", cpu="estimate", tracking="user")


# ---------------------------------------------------------------------- CodeCarbon's TDP table
@pytest.mark.parametrize(
    ("model", "name", "tdp"),
    [
        ("Intel(R) Xeon(R) Gold 6248R CPU @ 3.00GHz", "Intel Xeon Gold 6248R", 205.0),
        ("Intel(R) Core(TM) i7-10700 CPU @ 2.90GHz", "Intel Core i7-10700", 65.0),
        ("AMD Ryzen 7 PRO 4750U with Radeon Graphics", "AMD Ryzen 7 PRO 4750U", 15.0),
        ("Apple M2", "Apple M2", 22.0),
    ],
)
def test_codecarbon_table_widens_the_lookup(model, name, tdp):
    from energy_meter.sources.tdp import codecarbon_table, lookup_codecarbon, resolve_tdp

    assert len(codecarbon_table()) > 4800
    assert lookup_codecarbon(model) == (name, tdp)
    share, basis = resolve_tdp(model, n_cpus=2, logical_cpus=8, n_sockets=1)
    assert share == pytest.approx(tdp * 2 / 8)
    assert "CodeCarbon's cpu_power.csv" in basis and "no thread counts" in basis


def test_near_misses_are_not_matched_and_get_the_default():
    from energy_meter.sources.tdp import lookup_codecarbon

    assert lookup_codecarbon("Intel(R) Xeon(R) Processor") is None  # this VM: no model number
    assert lookup_codecarbon("AMD EPYC 7B13 64-Core Processor") is None  # cloud-only part
    model = resolve_model(model_name="Intel(R) Xeon(R) Processor", n_cpus=2)
    assert model.tdp_w == pytest.approx(2 * DEFAULT_WATTS_PER_THREAD)
