"""Table, CSV and JSON output, and errors for paths that cannot be written."""

from __future__ import annotations

import csv
import json

import pytest
from em_fakes import NO_PERMISSION, FakeGpu, FakeNvml

from energy_meter import EnergyMeter, OutputError
from energy_meter.report import (
    CSV_HEADER,
    append_jsonl,
    check_writable,
    format_quantity,
    format_table,
    write_csv,
    write_json,
)


@pytest.fixture
def results(clock):
    locked = FakeGpu(uuid="GPU-b", fail_calls={"nvmlDeviceGetHandleByIndex": NO_PERMISSION})
    nvml = FakeNvml([FakeGpu(uuid="GPU-a"), locked], clock)
    meter = EnergyMeter(nvml=nvml, cpu="estimate", tdp_w=10.0, rate_hz=0.01, clock=clock)
    with meter:
        meter.begin("episode-1")
        clock.advance(2.0)
        meter.end("episode-1")
    return [*meter.results, meter.result]


def test_format_quantity_uses_si_prefixes():
    assert format_quantity(68.5e6, "J") == "68.5 MJ"
    assert format_quantity(7960.0, "J") == "7.96 kJ"
    assert format_quantity(19.4, "W") == "19.4 W"
    assert format_quantity(0.004, "J") == "4 mJ"
    assert format_quantity(None, "J") == "-"
    assert format_quantity(55.0, "%") == "55.0 %"


def test_table_shows_provenance_and_reasons(results):
    table = format_table(results)
    lines = table.splitlines()
    assert lines[0].split() == ["window", "device", "energy", "idle", "net", "mean", "power",
                                "util", "provenance"]
    gpu0 = next(line for line in lines if line.startswith("episode-1") and " gpu:0 " in line)
    assert "200 J" in gpu0 and "counter" in gpu0 and "40.0 %" in gpu0
    gpu1 = next(line for line in lines if " gpu:1 " in line)
    assert "unavailable [1]" in gpu1
    assert any(line.startswith("[1] NVML cannot open this GPU") for line in lines)
    assert any("total gpu" in line and "(incomplete)" in line for line in lines)
    assert "note: CPU figures are estimates from utilisation, not measurements" in lines


def test_csv_has_one_row_per_device_and_total(tmp_path, results):
    path = write_csv(results, tmp_path / "r.csv")
    rows = list(csv.DictReader(path.open()))
    assert list(rows[0]) == list(CSV_HEADER)
    episode = [r for r in rows if r["window"] == "episode-1"]
    assert [r["row"] for r in episode] == ["gpu:0", "cpu:all", "gpu:1", "total:gpu", "total:cpu",
                                           "total:dram", "total:all"]
    assert float(episode[0]["energy_j"]) == pytest.approx(200.0)
    assert episode[0]["energy_j_provenance"] == "counter"
    assert episode[1]["energy_j_provenance"] == "estimated"
    assert episode[2]["energy_j"] == "" and episode[2]["energy_j_provenance"] == "unavailable"
    assert episode[3]["complete"] == "False" and "Insufficient Permissions" in episode[3]["note"]
    assert episode[5]["row"] == "total:dram" and episode[5]["complete"] == "False"


def test_csv_total_of_a_kind_with_nothing_measured_is_not_complete(tmp_path, clock):
    """No GPU here: total:gpu has unavailable figures, so it must not say complete=True."""
    meter = EnergyMeter(gpus="none", cpu="estimate", tdp_w=10.0, rate_hz=0.01, clock=clock)
    with meter:
        clock.advance(1.0)
    path = write_csv([meter.result], tmp_path / "r.csv")
    rows = {r["row"]: r for r in csv.DictReader(path.open())}
    assert rows["total:gpu"]["energy_j_provenance"] == "unavailable"
    assert rows["total:gpu"]["complete"] == "False"
    assert rows["total:cpu"]["complete"] == "True" and rows["total:all"]["complete"] == "True"
    assert meter.result.to_dict()["totals"]["gpu"]["complete"] is False


def test_json_and_jsonl(tmp_path, results):
    write_json(results[0].to_dict(), tmp_path / "w.json")
    assert json.loads((tmp_path / "w.json").read_text())["name"] == "episode-1"
    for result in results:
        append_jsonl(result.to_dict(), tmp_path / "rows.jsonl")
    rows = [json.loads(line) for line in (tmp_path / "rows.jsonl").read_text().splitlines()]
    assert [r["name"] for r in rows] == ["episode-1", "total"]


def test_unwritable_paths_are_clear_errors(tmp_path, results):
    with pytest.raises(OutputError, match=r"directory .* does not exist"):
        check_writable(tmp_path / "missing" / "out.json")
    with pytest.raises(OutputError, match="it is a directory"):
        write_json({}, tmp_path)
    with pytest.raises(OutputError, match=r"cannot write /proc/version"):
        write_json({}, "/proc/version")
    with pytest.raises(OutputError, match="does not exist"):
        write_csv(results, tmp_path / "nope" / "r.csv")
