"""The energy-meter command line, on short commands."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from energy_meter.cli import main

PY = sys.executable


def _nvml_works() -> bool:
    try:
        import pynvml

        pynvml.nvmlInit()
        pynvml.nvmlShutdown()
        return True
    except Exception:
        return False


def _rapl_present() -> bool:
    root = Path("/sys/class/powercap")
    return root.is_dir() and any(p.name.startswith("intel-rapl") for p in root.iterdir())


@pytest.mark.skipif(_nvml_works() or _rapl_present(), reason="this machine has a GPU or RAPL")
def test_devices_says_honestly_there_is_no_gpu_no_rapl_and_cpu_is_estimated(capsys):
    assert main(["devices"]) == 0
    out = capsys.readouterr().out
    assert "gpu      NVIDIA GPU: NVML could not start" in out
    assert "no RAPL zones under /sys/class/powercap" in out
    assert "cpu:all  energy      estimated" in out
    assert out.strip().endswith(
        "Summary: no GPU measured; no RAPL; CPU figures are estimates, not measurements."
    )


def test_devices_lists_a_fake_rapl_tree_and_json(rapl_tree, capsys):
    rapl_tree.two_sockets()
    assert main(["devices", "--gpus", "none", "--rapl-root", str(rapl_tree.root)]) == 0
    out = capsys.readouterr().out
    assert "RAPL: 4 zone(s)" in out and "estimate" not in out.split("Summary:")[1]
    assert main(["devices", "--json", "--gpus", "none", "--rapl-root", str(rapl_tree.root)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert sorted(s["device"] for s in info["sources"] if s["quantity"] == "energy") == [
        "cpu:0", "cpu:1", "dram:0", "dram:1"
    ]


def test_run_measures_a_short_command(tmp_path, capsys):
    out = tmp_path / "r.json"
    code = main(["run", "--rate", "50", "-o", str(out), "--csv", str(tmp_path / "r.csv"), "--",
                 PY, "-c", "import time; time.sleep(0.3)"])
    assert code == 0
    doc = json.loads(out.read_text())
    assert doc["format"] == "energy-meter-run" and doc["version"] == 1
    assert doc["status"] == "completed" and doc["exit_code"] == 0
    assert doc["command"][-1] == "import time; time.sleep(0.3)"
    assert doc["result"]["format"] == "energy-meter-window"
    assert doc["result"]["duration_s"] >= 0.3
    assert doc["power_trace"] and all(len(s["t"]) == len(s["power_w"]) for s in doc["power_trace"].values())
    err = capsys.readouterr().err
    assert "total all" in err and "command completed (exit 0)" in err
    assert (tmp_path / "r.csv").read_text().startswith("window,started_at")


def test_crashing_command_still_writes_the_partial_result(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["run", "-o", str(out), "--", PY, "-c", "import sys; sys.exit(3)"]) == 3
    doc = json.loads(out.read_text())
    assert doc["status"] == "failed" and doc["exit_code"] == 3
    assert doc["result"]["totals"]["all"]["energy_j"]["value"] is not None
    code = main(["run", "--overwrite", "-o", str(out), "--", PY, "-c", "import os; os.kill(os.getpid(), 9)"])
    assert code == 128 + 9
    assert json.loads(out.read_text())["status"] == "killed by SIGKILL"


def test_command_that_cannot_start(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["run", "-o", str(out), "--", str(tmp_path / "no-such-program")]) == 127
    doc = json.loads(out.read_text())
    assert doc["status"] == "not started" and "No such file" in doc["error"]


def test_unwritable_output_fails_before_the_command_runs(tmp_path, capsys):
    marker = tmp_path / "ran"
    code = main(["run", "-o", str(tmp_path / "missing" / "r.json"), "--",
                 PY, "-c", f"open({str(marker)!r}, 'w')"])
    assert code == 2
    err = capsys.readouterr().err
    assert "cannot write" in err and "does not exist" in err
    assert not marker.exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "--rate", "0", "--", PY, "-c", "0"], "sampling rate must be a positive"),
        (["run", "--rate", "-5", "--", PY, "-c", "0"], "sampling rate must be a positive"),
        (["idle", "--seconds", "0"], "positive number of seconds"),
        (["devices", "--gpus", "3"], "unknown GPU index 3"),
        (["devices", "--cpu", "rapl", "--rapl-root", "/nonexistent"], "RAPL was asked for"),
        (["show", "/nonexistent.json"], "cannot read /nonexistent.json"),
        (["show", "/proc/version"], "neither JSON nor JSONL"),
        (["run", "--idle", "/proc/version", "--", PY, "-c", "0"], "idle baseline /proc/version is not JSON"),
        (["run", "--region", "XYZ", "--", PY, "-c", "0"], "unknown region 'XYZ': use an ISO 3166-1"),
        (["run", "--carbon-intensity", "-1", "--", PY, "-c", "0"], "gCO2e per kWh >= 0"),
        (["run", "--rate", "1e9", "--", PY, "-c", "0"], "is above 1000 Hz"),
        (["idle", "--rate", "5000", "--seconds", "1"], "is above 1000 Hz"),
        (["run", "--checkpoint", "-1", "--", PY, "-c", "0"], "checkpoint interval must be a number of seconds >= 0.1"),
        (["run", "--checkpoint", "0", "--", PY, "-c", "0"], "checkpoint interval must be a number of seconds >= 0.1"),
        (["run", "--checkpoint", "nan", "--", PY, "-c", "0"], "checkpoint interval must be"),
    ],
)
def test_bad_input_is_a_clear_error(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("energy-meter: error: ") and message in err


def test_run_without_a_command_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["run", "--"])
    assert exit_info.value.code == 2
    assert "run needs a command" in capsys.readouterr().err


def test_idle_then_run_gives_net_energy(tmp_path, capsys):
    idle = tmp_path / "idle.json"
    # --allow-busy: the CPUs of the machine running the tests may be busy with other work
    assert main(["idle", "--seconds", "0.3", "--rate", "50", "-o", str(idle), "--allow-busy"]) == 0
    assert "idle power over 0.3 s (CPUs " in capsys.readouterr().out
    out = tmp_path / "r.json"
    assert main(["run", "--idle", str(idle), "--allow-busy", "-o", str(out), "--", PY, "-c", "0"]) == 0
    doc = json.loads(out.read_text())
    assert doc["idle"]["format"] == "energy-meter-idle"
    for device in doc["result"]["devices"]:
        assert device["idle_power_w"]["value"] is not None
        assert device["net_energy_j"]["value"] == pytest.approx(
            device["energy_j"]["value"] - device["idle_energy_j"]["value"]
        )
    assert main(["show", str(out)]) == 0
    assert "total all" in capsys.readouterr().out


def test_plot_draws_the_power_trace(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    out = tmp_path / "r.json"
    assert main(["run", "--rate", "50", "-o", str(out), "--", PY, "-c", "import time; time.sleep(0.2)"]) == 0
    assert main(["plot", str(out)]) == 0
    png = tmp_path / "r.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    window = tmp_path / "w.json"
    window.write_text(json.dumps(json.loads(out.read_text())["result"]))
    assert main(["plot", str(window)]) == 2
    assert "no power trace" in capsys.readouterr().err


def _start_run(tmp_path: Path, child_code: str) -> tuple[subprocess.Popen, Path]:
    out = tmp_path / "r.json"
    proc = subprocess.Popen(
        [PY, "-m", "energy_meter", "run", "-o", str(out), "--checkpoint", "0.2", "--", PY, "-c", child_code],
        stderr=subprocess.PIPE, text=True,
    )
    deadline = time.monotonic() + 20
    while not out.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert out.exists(), "no checkpoint was written"
    return proc, out


def test_checkpoint_survives_energy_meter_being_killed(tmp_path):
    pid_file = tmp_path / "child.pid"
    child = f"import os, time; open({str(pid_file)!r}, 'w').write(str(os.getpid())); time.sleep(30)"
    proc, out = _start_run(tmp_path, child)
    proc.kill()
    proc.wait()
    os.kill(int(pid_file.read_text()), signal.SIGKILL)  # the orphaned child
    doc = json.loads(out.read_text())
    assert doc["status"] == "running" and doc["exit_code"] is None
    assert doc["result"]["duration_s"] > 0


def test_sigterm_is_passed_on_and_the_result_written(tmp_path):
    proc, out = _start_run(tmp_path, "import time; time.sleep(30)")
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=20) == 128 + signal.SIGTERM
    doc = json.loads(out.read_text())
    assert doc["status"] == "killed by SIGTERM" and doc["exit_code"] == 143
    assert "command killed by SIGTERM" in proc.stderr.read()


def test_show_into_a_closed_pipe_ends_quietly(tmp_path):
    """`energy-meter show ... | head` used to end in a BrokenPipeError traceback."""
    out = tmp_path / "r.json"
    assert main(["run", "--rate", "50", "-o", str(out), "--", PY, "-c", "0"]) == 0
    window = json.loads(out.read_text())["result"]
    (tmp_path / "many.jsonl").write_text("\n".join(json.dumps(window) for _ in range(3000)))
    proc = subprocess.run(
        f"{PY} -m energy_meter show {tmp_path / 'many.jsonl'} | head -n 2",
        shell=True, capture_output=True, text=True, timeout=60,
    )
    assert proc.stdout.splitlines()[0].split()[:2] == ["window", "device"]
    assert "Traceback" not in proc.stderr and "BrokenPipeError" not in proc.stderr


def test_run_does_not_overwrite_an_existing_result(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("energy.json").write_text("precious")
    marker = tmp_path / "ran"
    assert main(["run", "--", PY, "-c", f"open({str(marker)!r}, 'w')"]) == 2
    err = capsys.readouterr().err
    assert "energy.json exists and would be overwritten: pass --overwrite" in err
    assert Path("energy.json").read_text() == "precious" and not marker.exists()
    Path("r.csv").write_text("precious")
    assert main(["run", "-o", "new.json", "--csv", "r.csv", "--", PY, "-c", "0"]) == 2
    assert "r.csv exists" in capsys.readouterr().err and not Path("new.json").exists()
    assert main(["run", "--overwrite", "--", PY, "-c", "0"]) == 0
    assert json.loads(Path("energy.json").read_text())["format"] == "energy-meter-run"


def test_busy_idle_baseline_is_refused_unless_allowed(tmp_path, capsys):
    """The busy check uses a baseline file recorded at 99.6 % CPU (as seen on a shared VM)."""
    busy = {"format": "energy-meter-idle", "version": 1, "measured_at": "2026-12-16T00:00:00+00:00",
            "duration_s": 30.0, "power_w": {},
            "utilization": {"cpu:all": {"value": 99.6, "unit": "%", "provenance": "counter"}}}
    idle = tmp_path / "idle.json"
    idle.write_text(json.dumps(busy))
    out = tmp_path / "r.json"
    assert main(["run", "--idle", str(idle), "-o", str(out), "--", PY, "-c", "0"]) == 2
    assert "99.6 % busy" in capsys.readouterr().err and not out.exists()
    assert main(["run", "--idle", str(idle), "--allow-busy", "-o", str(out), "--", PY, "-c", "0"]) == 0
    notes = json.loads(out.read_text())["result"]["notes"]
    assert any("99.6 % busy" in n for n in notes)


def test_run_with_carbon_from_a_region_and_from_the_user(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["run", "--cpu", "estimate", "--tdp", "36", "--region", "fra", "-o", str(out), "--",
                 PY, "-c", "import time; time.sleep(0.2)"]) == 0
    doc = json.loads(out.read_text())
    carbon = doc["carbon"]
    assert carbon["intensity"]["region"] == "FRA" and "France" in carbon["intensity"]["source"]
    energy_j = doc["result"]["totals"]["all"]["energy_j"]["value"]
    g = carbon["intensity"]["g_per_kwh"]
    assert carbon["gross_gco2e"]["value"] == pytest.approx(energy_j / 3.6e6 * g)
    assert carbon["gross_gco2e"]["provenance"] == "estimated"
    assert "gCO2e/kWh" in carbon["gross_gco2e"]["note"]
    assert "carbon: " in capsys.readouterr().err
    assert main(["show", str(out)]) == 0
    assert "carbon: " in capsys.readouterr().out
    assert main(["run", "--overwrite", "--carbon-intensity", "400", "-o", str(out), "--", PY, "-c", "0"]) == 0
    assert json.loads(out.read_text())["carbon"]["intensity"] == {
        "g_per_kwh": 400.0, "source": "given by the user", "region": None}
    assert main(["run", "--overwrite", "-o", str(out), "--", PY, "-c", "0"]) == 0
    assert json.loads(out.read_text())["carbon"] is None
    assert main(["regions"]) == 0
    assert "FRA " in capsys.readouterr().out


def test_run_serves_live_power_to_prometheus_on_loopback(tmp_path):
    pytest.importorskip("prometheus_client")
    import socket
    import urllib.request

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "r.json"
    proc = subprocess.Popen(
        [PY, "-m", "energy_meter", "run", "--prometheus", str(port), "--rate", "20", "-o", str(out),
         "--", PY, "-c", "import time; time.sleep(30)"],
        stderr=subprocess.PIPE, text=True,
    )
    try:
        deadline, body = time.monotonic() + 20, ""
        while time.monotonic() < deadline and "energy_meter_power_watts{" not in body:
            try:
                body = urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=2).read().decode()
            except OSError:
                time.sleep(0.1)
        assert 'energy_meter_power_watts{device="cpu:all",kind="cpu",provenance="estimated"}' in body
        assert "energy_meter_energy_joules_total{" in body
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=20)
    assert json.loads(out.read_text())["status"] == "killed by SIGTERM"


def test_run_in_process_mode_measures_the_commands_share(tmp_path, capsys):
    out = tmp_path / "r.json"
    code = main(["run", "--tracking", "process", "--cpu", "estimate", "--tdp", "20", "--rate", "20",
                 "-o", str(out), "--", PY, "-c",
                 "import time\nt = time.process_time()\nwhile time.process_time() - t < 0.4: pass"])
    assert code == 0
    result = json.loads(out.read_text())["result"]
    (cpu,) = [d for d in result["devices"] if d["kind"] == "cpu"]
    assert cpu["device"] == "cpu:process" and cpu["energy_j"]["provenance"] == "estimated"
    assert cpu["energy_j"]["value"] > 0
    assert result["utilization"]["cpu:process"]["value"] > 0
