"""EnergyMeter: overlapping windows, decorator, idle baseline, results, bad input."""

from __future__ import annotations

import json
import threading
import time

import pytest
from em_fakes import NO_PERMISSION, FakeGpu, FakeNvml, SyntheticCounter, SyntheticPower

from energy_meter import (
    ConfigError,
    EnergyMeter,
    IdleBaseline,
    Provenance,
    ResultFormatError,
    WindowError,
    WindowResult,
)


def _meter(clock, watts=10.0, **kwargs):
    source = SyntheticCounter(lambda t: watts * t, clock, device="cpu:0")
    return EnergyMeter(discover_devices=False, sources=[source], rate_hz=0.01, clock=clock, **kwargs)


def test_overlapping_and_nested_windows(clock):
    meter = _meter(clock)
    with meter:
        meter.begin("a")
        clock.advance(1.0)
        meter.begin("b")
        clock.advance(2.0)
        meter.begin("c")
        clock.advance(0.5)
        a = meter.end("a")  # a: 3.5 s, overlaps b and c
        clock.advance(1.0)
        c = meter.end("c")  # c: 1.5 s, inside b
        b = meter.end("b")  # b: 3.5 s, from 1.0 to 4.5
    assert [r.name for r in meter.results] == ["a", "c", "b"]
    for result, seconds in ((a, 3.5), (b, 3.5), (c, 1.5)):
        assert result.duration_s == pytest.approx(seconds)
        assert result.total.energy_j.value == pytest.approx(10.0 * seconds)
        assert result.total.mean_power_w.value == pytest.approx(10.0)
    assert b.start_s == pytest.approx(1.0)
    assert meter.result.name == "total" and meter.result.duration_s == pytest.approx(4.5)


def test_windows_from_two_threads(clock):
    meter = _meter(clock)
    errors = []

    def worker(name):
        try:
            meter.begin(name)
            meter.end(name)
        except Exception as err:  # pragma: no cover - reported below
            errors.append(err)

    with meter:
        threads = [threading.Thread(target=worker, args=(f"t{i}",)) for i in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert errors == []
    assert sorted(r.name for r in meter.results) == [f"t{i}" for i in range(8)]


def test_window_misuse_gives_clear_errors(clock):
    meter = _meter(clock)
    with pytest.raises(WindowError, match="not running: call start"):
        meter.begin("x")
    with meter:
        with pytest.raises(WindowError, match=r"cannot end window 'never': it was never begun.*open windows: none"):
            meter.end("never")
        meter.begin("x")
        with pytest.raises(WindowError, match="window 'x' is already open"):
            meter.begin("x")
        with pytest.raises(WindowError, match=r"open windows: 'x'"):
            meter.end("y")
        with pytest.raises(WindowError, match="non-empty string"):
            meter.begin("")
        meter.end("x")
        with pytest.raises(WindowError, match="never begun or has already ended"):
            meter.end("x")
        with pytest.raises(WindowError, match="already started"):
            meter.start()
    with pytest.raises(WindowError, match="has been stopped"):
        meter.begin("z")


def test_open_windows_are_ended_when_the_meter_stops(clock):
    meter = _meter(clock)
    with meter:
        meter.begin("left-open")
        clock.advance(2.0)
    assert meter.results[0].name == "left-open"
    assert meter.results[0].total.energy_j.value == pytest.approx(20.0)


def test_decorator_and_context_manager(clock):
    meter = _meter(clock)

    @meter.measure()
    def step(seconds):
        clock.advance(seconds)
        return "done"

    @meter.measure("failing")
    def fails():
        clock.advance(1.0)
        raise RuntimeError("boom")

    with meter:
        assert step(2.0) == "done"
        with pytest.raises(RuntimeError, match="boom"):
            fails()
        with meter.window("ctx") as handle:
            clock.advance(0.5)
            assert handle.result is None
    names = [r.name for r in meter.results]
    assert names == ["test_decorator_and_context_manager.<locals>.step", "failing", "ctx"]
    assert [r.total.energy_j.value for r in meter.results] == pytest.approx([20.0, 10.0, 5.0])
    assert handle.result is meter.results[-1]


def test_idle_baseline_gives_idle_share_and_net_energy(clock):
    power = {"w": 25.0}
    energy = {"j": 0.0, "t": clock()}

    def counter(t):  # integrates a piecewise-constant power
        energy["j"] += power["w"] * (t - energy["t"])
        energy["t"] = t
        return energy["j"]

    meter = EnergyMeter(discover_devices=False, rate_hz=0.01, clock=clock,
                        sources=[SyntheticCounter(counter, clock, device="gpu:0", kind="gpu")])
    with meter:
        result_without = None
        meter.begin("before-idle")
        clock.advance(1.0)
        result_without = meter.end("before-idle")
        # measure_idle sleeps for real; the fake clock moves meanwhile from a timer
        timer = threading.Timer(0.02, clock.advance, args=(4.0,))
        timer.start()
        idle = meter.measure_idle(seconds=0.05)
        timer.join()
        assert idle.power("gpu:0").value == pytest.approx(25.0)
        power["w"] = 115.0
        meter.begin("episode")
        clock.advance(10.0)
        episode = meter.end("episode")
    dev = episode.device("gpu:0")
    assert dev.energy_j.value == pytest.approx(1150.0)
    assert dev.idle_power_w.value == pytest.approx(25.0)
    assert dev.idle_energy_j.value == pytest.approx(250.0)
    assert dev.net_energy_j.value == pytest.approx(900.0)
    assert episode.gpu.net_energy_j.value == pytest.approx(900.0)
    assert episode.idle_baseline["duration_s"] == pytest.approx(4.0)
    missing = result_without.device("gpu:0").net_energy_j
    assert missing.provenance is Provenance.UNAVAILABLE and "no idle baseline" in missing.note


@pytest.mark.parametrize("seconds", [0, -1, float("nan"), "5"])
def test_bad_idle_duration(clock, seconds):
    with _meter(clock) as meter, pytest.raises(ConfigError, match="positive number of seconds"):
        meter.measure_idle(seconds)


def test_result_json_has_stable_keys_and_round_trips(clock):
    locked = FakeGpu(uuid="GPU-b", fail_calls={"nvmlDeviceGetHandleByIndex": NO_PERMISSION})
    nvml = FakeNvml([FakeGpu(uuid="GPU-a"), locked], clock)
    meter = EnergyMeter(nvml=nvml, cpu="estimate", rate_hz=0.01, clock=clock)
    with meter:
        meter.begin("episode-3")
        clock.advance(2.0)
        result = meter.end("episode-3")
    doc = json.loads(json.dumps(result.to_dict(), allow_nan=False))
    assert doc["format"] == "energy-meter-window" and doc["version"] == 1
    assert list(doc) == ["format", "version", "name", "started_at", "start_s", "duration_s",
                         "sampling", "idle_baseline", "devices", "totals", "utilization", "notes"]
    assert list(doc["totals"]) == ["gpu", "cpu", "dram", "all"]
    dev_keys = ["device", "kind", "name", "method", "samples", "energy_j", "mean_power_w",
                "idle_power_w", "idle_energy_j", "net_energy_j"]
    assert all(list(d) == dev_keys for d in doc["devices"])
    assert list(doc["devices"][0]["energy_j"]) == ["value", "unit", "provenance", "approximate", "note"]
    locked = next(d for d in doc["devices"] if d["device"] == "gpu:1")
    assert locked["energy_j"]["provenance"] == "unavailable"
    assert "Insufficient Permissions" in locked["energy_j"]["note"]
    assert doc["totals"]["gpu"]["complete"] is False
    assert WindowResult.from_dict(doc) == result
    with pytest.raises(ResultFormatError, match="not an 'energy-meter-window' document"):
        WindowResult.from_dict({"format": "something-else"})
    with pytest.raises(ResultFormatError, match="version 2 is not supported"):
        WindowResult.from_dict({**doc, "version": 2})


def test_idle_baseline_round_trips(tmp_path, clock):
    meter = EnergyMeter(discover_devices=False, rate_hz=0.01, clock=clock,
                        sources=[SyntheticPower(lambda t: 30.0, clock)])
    with meter:
        baseline = meter.measure_idle(0.01)
    path = tmp_path / "idle.json"
    path.write_text(json.dumps(baseline.to_dict()))
    assert IdleBaseline.load(path) == baseline
    with pytest.raises(ResultFormatError, match="not JSON"):
        (tmp_path / "bad.json").write_text("{")
        IdleBaseline.load(tmp_path / "bad.json")


def test_duplicate_source_ids_are_rejected(clock):
    a = SyntheticPower(lambda t: 1.0, clock)
    b = SyntheticPower(lambda t: 2.0, clock)
    with pytest.raises(ConfigError, match="same id: gpu:9/energy"):
        EnergyMeter(discover_devices=False, sources=[a, b])


def test_unknown_cpu_choice_and_gpu_selection():
    with pytest.raises(ConfigError, match="valid choices are auto, rapl, estimate, none"):
        EnergyMeter(cpu="msr")
    with pytest.raises(ConfigError, match="use 'auto', 'none' or indices"):
        EnergyMeter(gpus="first")


def test_real_meter_on_this_machine_reports_estimates_and_utilisation():
    """No fakes: whatever this machine has. Here: no GPU, no RAPL, so the CPU is estimated."""
    with EnergyMeter(rate_hz=50) as meter:
        meter.begin("busy")
        deadline = time.monotonic() + 0.3
        while time.monotonic() < deadline:
            pass
        busy = meter.end("busy")
    util = busy.utilization["cpu:all"]
    assert util.provenance is Provenance.COUNTER and util.value > 20.0  # one core spun
    assert busy.duration_s == pytest.approx(0.3, abs=0.1)
    assert busy.device(busy.devices[0].device).samples >= 5
    labels = {d.device: d.energy_j.provenance for d in busy.devices}
    if "cpu:all" in labels:
        assert labels["cpu:all"] is Provenance.ESTIMATED
    assert json.dumps(busy.to_dict(), allow_nan=False)


def test_overlapping_windows_say_they_are_not_additive(clock):
    """Three concurrent decorator windows each see the whole device: not additive, and said so."""
    meter = _meter(clock)

    @meter.measure("step")
    def step():
        clock.advance(1.0)

    with meter:
        meter.begin("a")
        meter.begin("b")
        clock.advance(1.0)
        a = meter.end("a")
        b = meter.end("b")
        step()
        meter.begin("alone")
        clock.advance(1.0)
        alone = meter.end("alone")
    assert a.total.energy_j.value == pytest.approx(10.0) == b.total.energy_j.value
    (note,) = [n for n in a.notes if "overlapped" in n]
    assert "'b'" in note and "not additive" in note
    assert any("overlapped window(s) 'a'" in n for n in b.notes)
    assert not any("overlapped" in n for n in alone.notes + meter.results[2].notes)
    assert not any("overlapped" in n for n in meter.result.notes)  # the whole run is not a user window
