"""Measure a whole command, the way the paper measured training: ``energy-meter run -- CMD``.

The result is written as an ``energy-meter-run`` document (FORMAT.md) when the command
ends, however it ends, and every ``checkpoint_s`` seconds meanwhile (status ``running``),
so a crash of the command, or of energy-meter itself, still leaves a partial result.
"""

from __future__ import annotations

import math
import platform
import signal
import subprocess
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from energy_meter import __version__
from energy_meter.carbon import GridIntensity, carbon_document
from energy_meter.errors import ConfigError
from energy_meter.meter import EnergyMeter
from energy_meter.report import write_json
from energy_meter.result import FORMAT_VERSION, WindowResult

RUN_FORMAT = "energy-meter-run"


@dataclass(frozen=True)
class RunOutcome:
    """How the command ended and what was measured."""

    status: str  # completed, failed, interrupted, killed by SIGNAL, not started
    exit_code: int  # the command's exit status as a shell reports it (128 + signal)
    result: WindowResult
    document: dict[str, Any]


def _status(returncode: int | None) -> tuple[str, int]:
    if returncode is None:
        return "not started", 127
    if returncode == 0:
        return "completed", 0
    if returncode > 0:
        return "failed", returncode
    signum = -returncode
    try:
        name = signal.Signals(signum).name
    except ValueError:
        name = f"signal {signum}"
    return ("interrupted" if signum == signal.SIGINT else f"killed by {name}"), 128 + signum


def run_document(
    command: Sequence[str],
    meter: EnergyMeter,
    result: WindowResult,
    status: str,
    exit_code: int | None,
    started_at: str,
    error: str | None = None,
    carbon: GridIntensity | None = None,
) -> dict[str, Any]:
    """The ``energy-meter-run`` document (``carbon`` is null without a grid intensity)."""
    return {
        "format": RUN_FORMAT,
        "version": FORMAT_VERSION,
        "energy_meter_version": __version__,
        "host": platform.node(),
        "command": list(command),
        "started_at": started_at,
        "status": status,
        "exit_code": exit_code,
        "error": error,
        "devices": meter.devices(),
        "idle": None if meter.idle is None else meter.idle.to_dict(),
        "result": result.to_dict(),
        "carbon": None if carbon is None else carbon_document(result.total, carbon),
        "power_trace": meter.power_trace(),
    }


#: The shortest interval between two checkpoints of a run's result (seconds).
MIN_CHECKPOINT_S = 0.1


def run_command(
    command: Sequence[str],
    meter: EnergyMeter,
    output: Path | str | None = None,
    *,
    idle_seconds: float | None = None,
    checkpoint_s: float = 60.0,
    refuse_busy_idle: bool = False,
    carbon: GridIntensity | None = None,
    prometheus_port: int | None = None,
    prometheus_addr: str = "127.0.0.1",
) -> RunOutcome:
    """Start ``meter``, optionally measure idle, run ``command``, stop, write ``output``.

    While the command runs, SIGINT is left to the command (the terminal sends it to both)
    and SIGTERM is passed on to it; either way the result is written. With
    ``refuse_busy_idle`` an idle baseline measured on busy CPUs stops the run before the
    command starts (:class:`~energy_meter.errors.BusyBaselineError`). ``carbon`` adds
    gCO2e figures; ``prometheus_port`` serves live power meanwhile (loopback by default).
    """
    if not command:
        raise ValueError("no command given")
    if isinstance(checkpoint_s, bool) or not isinstance(checkpoint_s, int | float) or not (
            math.isfinite(checkpoint_s) and checkpoint_s >= MIN_CHECKPOINT_S):
        raise ConfigError(f"checkpoint interval must be a number of seconds >= {MIN_CHECKPOINT_S:g} (each "
                          f"checkpoint rewrites the whole result file), got {checkpoint_s!r}")
    started_at = datetime.now(UTC).isoformat()
    server = None
    if prometheus_port is not None:
        from energy_meter.prometheus import serve

        try:
            server, _thread = serve(meter, prometheus_port, prometheus_addr)
        except OSError as err:
            raise ConfigError(
                f"cannot serve Prometheus metrics on {prometheus_addr}:{prometheus_port}: "
                f"{err.strerror or err} (choose another --prometheus port)"
            ) from err
    meter.start()
    try:
        if idle_seconds:
            meter.measure_idle(idle_seconds, refuse_busy=refuse_busy_idle)
        returncode, error = _supervise(command, meter, output, started_at, checkpoint_s, carbon)
    finally:
        if meter.running:
            meter.stop()
        if server is not None:
            server.shutdown()
    status, exit_code = _status(returncode)
    assert meter.result is not None
    doc = run_document(command, meter, meter.result, status, exit_code if returncode is not None else None,
                       started_at, error, carbon)
    if output is not None:
        write_json(doc, output)
    return RunOutcome(status, exit_code, meter.result, doc)


def _supervise(
    command: Sequence[str],
    meter: EnergyMeter,
    output: Path | str | None,
    started_at: str,
    checkpoint_s: float,
    carbon: GridIntensity | None = None,
) -> tuple[int | None, str | None]:
    try:
        child = subprocess.Popen(list(command))
    except OSError as err:
        return None, f"cannot start {command[0]!r}: {err.strerror or err}"
    handlers = threading.current_thread() is threading.main_thread()
    if handlers:
        previous_int = signal.signal(signal.SIGINT, signal.SIG_IGN)
        previous_term = signal.signal(signal.SIGTERM, lambda signum, frame: child.send_signal(signum))
    try:
        while True:
            try:
                return child.wait(timeout=checkpoint_s), None
            except subprocess.TimeoutExpired:
                if output is not None:
                    partial = run_document(command, meter, meter.snapshot(), "running", None,
                                           started_at, carbon=carbon)
                    write_json(partial, output)
    finally:
        if handlers:
            signal.signal(signal.SIGINT, previous_int)
            signal.signal(signal.SIGTERM, previous_term)
