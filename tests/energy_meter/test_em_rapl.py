"""RAPL source on FAKE sysfs trees (this machine has no RAPL)."""

from __future__ import annotations

from pathlib import Path

import pytest

from energy_meter import EnergyMeter, Provenance, SourceUnavailableError
from energy_meter.errors import CounterDiscontinuity
from energy_meter.sources import discover
from energy_meter.sources.rapl import ASSUMED_MAX_POWER_W, RaplCounter, discover_rapl

MAX = 262_143_328_850


def _devices(found):
    return sorted(s.info.device for s in found.sources)


def test_two_sockets_with_dram_use_packages_and_dram_only(rapl_tree):
    found = discover_rapl(rapl_tree.two_sockets().root)
    assert _devices(found) == ["cpu:0", "cpu:1", "dram:0", "dram:1"]
    assert found.unavailable == []
    notes = " | ".join(found.notes)
    assert "intel-rapl:2 (psys): overlaps the package zones" in notes
    for sub in ("intel-rapl:0:0 (core)", "intel-rapl:1:1 (uncore)"):
        assert f"{sub}: contained in its package zone" in notes
    kinds = {s.info.device: s.info.kind for s in found.sources}
    assert kinds == {"cpu:0": "cpu", "cpu:1": "cpu", "dram:0": "dram", "dram:1": "dram"}
    assert all(s.info.provenance is Provenance.COUNTER for s in found.sources)


def test_packages_are_not_double_counted_with_psys_or_subzones(rapl_tree, clock):
    rapl_tree.two_sockets()
    meter = EnergyMeter(gpus="none", cpu="rapl", rapl_root=rapl_tree.root, rate_hz=0.01, clock=clock)
    with meter:
        meter.begin("w")
        clock.advance(2.0)
        # package-0 +10 J, package-1 +20 J, dram-0 +1 J, dram-1 +2 J; psys and core move too
        rapl_tree.set("intel-rapl:0", 1_000_000 + 10_000_000)
        rapl_tree.set("intel-rapl:1", 2_000_000 + 20_000_000)
        rapl_tree.set("intel-rapl:0:2", 300_000 + 1_000_000)
        rapl_tree.set("intel-rapl:1:2", 300_000 + 2_000_000)
        rapl_tree.set("intel-rapl:2", 9_000_000 + 50_000_000)
        rapl_tree.set("intel-rapl:0:0", 500_000 + 9_000_000)
        result = meter.end("w")
    assert result.device("cpu:0").energy_j.value == pytest.approx(10.0)
    assert result.cpu.energy_j.value == pytest.approx(30.0)
    assert result.totals["dram"].energy_j.value == pytest.approx(3.0)
    assert result.total.energy_j.value == pytest.approx(33.0)
    assert result.cpu.mean_power_w.value == pytest.approx(15.0)
    assert result.total.energy_j.provenance is Provenance.COUNTER


def test_mmio_duplicate_zone_is_skipped(rapl_tree):
    rapl_tree.zone("intel-rapl:0", "package-0", 10)
    rapl_tree.zone("intel-rapl-mmio:0", "package-0", 10)
    found = discover_rapl(rapl_tree.root)
    assert _devices(found) == ["cpu:0"]
    assert found.sources[0].zone.interface == "intel-rapl"
    assert any("intel-rapl-mmio:0" in n and "not summed twice" in n for n in found.notes)


def test_counter_wrap_around_is_corrected(rapl_tree):
    path = rapl_tree.zone("intel-rapl:0", "package-0", MAX - 1_000_000)
    counter = discover_rapl(rapl_tree.root).sources[0]
    assert isinstance(counter, RaplCounter)
    rapl_tree.set("intel-rapl:0", MAX - 500_000)
    assert counter.read() == pytest.approx(0.5)
    rapl_tree.set("intel-rapl:0", 2_000_000)  # wrapped past max_energy_range_uj
    assert counter.read() == pytest.approx(0.5 + 0.5 + 2.0)
    rapl_tree.set("intel-rapl:0", 2_000_001)
    assert counter.read() == pytest.approx(3.000001)
    assert (path / "energy_uj").exists()


def test_window_across_a_wrap_has_the_right_energy(rapl_tree, clock):
    rapl_tree.zone("intel-rapl:0", "package-0", MAX - 1_000_000)
    meter = EnergyMeter(gpus="none", cpu="rapl", rapl_root=rapl_tree.root, rate_hz=0.01, clock=clock)
    with meter:
        meter.begin("w")
        clock.advance(1.0)
        rapl_tree.set("intel-rapl:0", 2_000_000)
        result = meter.end("w")
    energy = result.device("cpu:0").energy_j
    assert energy.value == pytest.approx(3.0)
    assert energy.provenance is Provenance.COUNTER and energy.note is None


def test_polling_period_is_derived_from_the_counter_range(rapl_tree):
    max_range = 1_000_000_000  # 1 kJ: wraps in 1 s at the assumed maximum power
    rapl_tree.zone("intel-rapl:0", "package-0", 0, max_range_uj=max_range)
    meter = EnergyMeter(gpus="none", cpu="rapl", rapl_root=rapl_tree.root, rate_hz=1.0)
    wrap = max_range * 1e-6 / ASSUMED_MAX_POWER_W
    assert meter.sampler.period_s == pytest.approx(wrap / 2)
    assert any("read at least twice per wrap" in n for n in meter.sampler.notes)
    default = EnergyMeter(gpus="none", cpu="rapl", rapl_root=rapl_tree.two_sockets().root)
    assert default.sampler.period_s == pytest.approx(0.1)  # 10 Hz is fast enough for 262 kJ


def test_gap_longer_than_the_wrap_period_makes_the_window_unavailable(rapl_tree, clock):
    rapl_tree.zone("intel-rapl:0", "package-0", 0, max_range_uj=1_000_000_000)
    meter = EnergyMeter(gpus="none", cpu="rapl", rapl_root=rapl_tree.root, rate_hz=10, clock=clock)
    with meter:
        meter.begin("w")
        clock.advance(5.0)  # no read for 5 s, the counter could have wrapped several times
        result = meter.end("w")
    energy = result.device("cpu:0").energy_j
    assert energy.provenance is Provenance.UNAVAILABLE
    assert "wraps may have been missed" in energy.note


def test_missing_max_range_is_reported_and_a_wrap_breaks_the_trace(rapl_tree, clock):
    rapl_tree.zone("intel-rapl:0", "package-0", 5_000_000, max_range_uj=None)
    found = discover_rapl(rapl_tree.root)
    counter = found.sources[0]
    assert counter.info.wrap_period_s is None
    assert "max_energy_range_uj is missing" in counter.info.notes[0]
    rapl_tree.set("intel-rapl:0", 1_000)
    with pytest.raises(CounterDiscontinuity, match="max_energy_range_uj is missing"):
        counter.read()

    rapl_tree.set("intel-rapl:0", 5_000_000)
    meter = EnergyMeter(gpus="none", cpu="rapl", rapl_root=rapl_tree.root, rate_hz=0.01, clock=clock)
    with meter:
        meter.begin("across")
        clock.advance(1.0)
        rapl_tree.set("intel-rapl:0", 1_000)  # wrapped: amount unknown
        meter.sampler.sample()
        meter.begin("after")
        clock.advance(1.0)
        rapl_tree.set("intel-rapl:0", 2_001_000)
        after = meter.end("after")
        across = meter.end("across")
    assert across.device("cpu:0").energy_j.provenance is Provenance.UNAVAILABLE
    assert "cannot be corrected" in across.device("cpu:0").energy_j.note
    assert after.device("cpu:0").energy_j.value == pytest.approx(2.0)


def _denying_reader(path: Path) -> str:
    """Simulates a non-root user (tests run as root, which chmod cannot stop)."""
    if path.name == "energy_uj":
        raise PermissionError(13, "Permission denied", str(path))
    return path.read_text()


def test_permission_denied_is_reported_with_the_exact_fix(rapl_tree):
    rapl_tree.two_sockets()
    found = discover_rapl(rapl_tree.root, read=_denying_reader)
    assert found.sources == []
    assert sorted(u.device for u in found.unavailable) == ["cpu:0", "cpu:1", "dram:0", "dram:1"]
    entry = found.unavailable[0]
    assert "permission denied" in entry.reason and "CVE-2020-8694" in entry.reason
    expected = " ".join(
        str(rapl_tree.root / z / "energy_uj")
        for z in ("intel-rapl:0", "intel-rapl:1", "intel-rapl:0:2", "intel-rapl:1:2")
    )
    assert entry.fix.endswith(f"sudo chmod a+r {expected}")


def test_explicit_rapl_request_fails_with_the_reason_and_fix(tmp_path, monkeypatch):
    import energy_meter.sources as sources

    with pytest.raises(SourceUnavailableError, match="no RAPL zones under") as info:
        discover("none", "rapl", rapl_root=tmp_path / "absent")
    assert "modprobe intel_rapl_msr" in str(info.value)

    tree = tmp_path / "tree"
    tree.mkdir()
    (tree / "intel-rapl:0").mkdir()
    (tree / "intel-rapl:0" / "name").write_text("package-0\n")
    (tree / "intel-rapl:0" / "energy_uj").write_text("1\n")
    monkeypatch.setattr(
        sources, "discover_rapl", lambda root: discover_rapl(root, read=_denying_reader)
    )
    with pytest.raises(SourceUnavailableError, match="CVE-2020-8694") as info:
        discover("none", "rapl", rapl_root=tree)
    assert "sudo chmod a+r" in str(info.value)
    # auto falls back to the estimate, keeping the reason as a note, not as a device
    found = discover("none", "auto", rapl_root=tree)
    assert [s.info.provenance for s in found.sources if s.info.quantity == "energy"] == [
        Provenance.ESTIMATED
    ]
    assert all(not u.affects_totals for u in found.unavailable)


def test_unreadable_dram_zone_makes_the_total_incomplete(rapl_tree, clock, monkeypatch):
    rapl_tree.zone("intel-rapl:0", "package-0", 0)
    rapl_tree.zone("intel-rapl:0:2", "dram", 0)

    def reader(path: Path) -> str:
        if path.parent.name == "intel-rapl:0:2" and path.name == "energy_uj":
            raise PermissionError(13, "Permission denied", str(path))
        return path.read_text()

    import energy_meter.sources as sources

    monkeypatch.setattr(sources, "discover_rapl", lambda root: discover_rapl(root, read=reader))
    meter = EnergyMeter(gpus="none", cpu="rapl", rapl_root=rapl_tree.root, rate_hz=0.01, clock=clock)
    with meter:
        meter.begin("w")
        clock.advance(1.0)
        rapl_tree.set("intel-rapl:0", 4_000_000)
        result = meter.end("w")
    assert result.cpu.energy_j.value == pytest.approx(4.0) and result.cpu.complete
    assert result.totals["dram"].energy_j.provenance is Provenance.UNAVAILABLE
    assert not result.total.complete
    assert result.total.excluded[0].startswith("dram:0: ")
    assert result.total.energy_j.value == pytest.approx(4.0)


# ---------------------------------------------------------------- multi-die and TPMI zones
def test_multi_die_packages_are_measured_per_die(rapl_tree, clock):
    """Intel multi-die packages (FAKE tree): one counter per die, all of them summed."""
    rapl_tree.zone("intel-rapl:0", "package-0-die-0", 1_000_000)
    rapl_tree.zone("intel-rapl:0:0", "dram", 100)
    rapl_tree.zone("intel-rapl:1", "package-0-die-1", 7_000_000)
    found = discover("none", "auto", rapl_root=rapl_tree.root)
    energy = sorted(s.info.device for s in found.sources if s.info.quantity == "energy")
    assert energy == ["cpu:0-die-0", "cpu:0-die-1", "dram:0-die-0"]  # no estimate fallback
    meter = EnergyMeter(gpus="none", cpu="auto", rapl_root=rapl_tree.root, rate_hz=0.01, clock=clock)
    with meter:
        meter.begin("w")
        clock.advance(1.0)
        rapl_tree.set("intel-rapl:0", 1_000_000 + 5_000_000)
        rapl_tree.set("intel-rapl:1", 7_000_000 + 6_000_000)
        result = meter.end("w")
    assert result.cpu.energy_j.value == pytest.approx(11.0)
    assert result.cpu.energy_j.provenance is Provenance.COUNTER


def test_die_zones_repeating_one_package_counter_are_counted_once(rapl_tree, clock):
    """Some AMD kernels (FAKE tree): every die zone reads the same package counter."""
    for die in range(4):
        rapl_tree.zone(f"intel-rapl:{die}", f"package-0-die-{die}", 42_000_000)
    found = discover_rapl(rapl_tree.root)
    assert _devices(found) == ["cpu:0"]
    assert sum("reads the same package counter" in n for n in found.notes) == 3
    meter = EnergyMeter(gpus="none", cpu="rapl", rapl_root=rapl_tree.root, rate_hz=0.01, clock=clock)
    with meter:
        meter.begin("w")
        clock.advance(1.0)
        for die in range(4):
            rapl_tree.set(f"intel-rapl:{die}", 42_000_000 + 9_000_000)
        result = meter.end("w")
    assert result.cpu.energy_j.value == pytest.approx(9.0)  # not 36


def test_tpmi_zones_are_used_and_not_doubled_with_msr(rapl_tree):
    rapl_tree.zone("intel-rapl-tpmi:0", "package-0", 10)
    rapl_tree.zone("intel-rapl-tpmi:1", "package-1", 20)
    found = discover_rapl(rapl_tree.root)
    assert _devices(found) == ["cpu:0", "cpu:1"]
    assert {s.zone.interface for s in found.sources} == {"intel-rapl-tpmi"}
    rapl_tree.zone("intel-rapl:0", "package-0", 10)
    found = discover_rapl(rapl_tree.root)
    assert _devices(found) == ["cpu:0", "cpu:1"]
    assert next(s for s in found.sources if s.info.device == "cpu:0").zone.interface == "intel-rapl"
    assert any("intel-rapl-tpmi:0" in n and "not summed twice" in n for n in found.notes)
