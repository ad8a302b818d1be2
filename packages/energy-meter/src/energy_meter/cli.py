"""Command line: ``energy-meter devices | idle | run | show | plot``."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from energy_meter import __version__
from energy_meter.carbon import GridIntensity, region_intensity, regions
from energy_meter.errors import BusyBaselineError, EnergyMeterError, OutputError, ResultFormatError
from energy_meter.idle import IdleBaseline
from energy_meter.meter import EnergyMeter
from energy_meter.provenance import Provenance
from energy_meter.report import (
    check_writable,
    format_quantity,
    format_table,
    read_json,
    write_csv,
    write_json,
)
from energy_meter.result import WindowResult
from energy_meter.runner import RUN_FORMAT, run_command
from energy_meter.sources import CPU_CHOICES, CPU_CURVES, TRACKING_MODES, parse_gpus
from energy_meter.sources.rapl import DEFAULT_ROOT


def _add_device_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--gpus", default="auto",
                        help="'auto' (every visible GPU), 'none', or CUDA indices like 0,1")
    parser.add_argument("--cpu", default="auto", choices=CPU_CHOICES,
                        help="CPU energy source (default: RAPL where readable, else estimate)")
    parser.add_argument("--tdp", type=float, default=None, metavar="W",
                        help="CPU TDP in watts for the estimate (default: from the TDP table)")
    parser.add_argument("--cpu-idle", type=float, default=None, metavar="W",
                        help="CPU idle power in watts for the estimate (default: 10%% of TDP)")
    parser.add_argument("--cpu-curve", default="linear", choices=tuple(CPU_CURVES),
                        help="CPU estimate's power curve: linear (default) or cubic "
                             "(CodeCarbon's machine mode, TDP x (0.1 + 0.9 load^3))")
    parser.add_argument("--tracking", default="machine", choices=TRACKING_MODES,
                        help="machine: every process counts (default); process: the CPU "
                             "estimate is this process tree's share (for run: the command's)")
    parser.add_argument("--rapl-root", default=str(DEFAULT_ROOT), help=argparse.SUPPRESS)


def _add_rate(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rate", type=float, default=10.0, metavar="HZ",
                        help="sampling rate in Hz (default 10)")


def _meter(args: argparse.Namespace, idle: IdleBaseline | None = None) -> EnergyMeter:
    return EnergyMeter(
        rate_hz=getattr(args, "rate", 10.0), gpus=parse_gpus(args.gpus), cpu=args.cpu,
        tdp_w=args.tdp, cpu_idle_w=args.cpu_idle, rapl_root=args.rapl_root, idle=idle,
        tracking=args.tracking, cpu_curve=args.cpu_curve,
    )


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid port {text!r}: use an integer 0-65535") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"invalid port {port}: use an integer 0-65535")
    return port


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (one sub-command per job)."""
    parser = argparse.ArgumentParser(
        prog="energy-meter",
        description="GPU and CPU power and energy, with provenance for every figure.",
    )
    parser.add_argument("--version", action="version", version=f"energy-meter {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    devices = sub.add_parser("devices", help="list what can be measured here, and why not otherwise")
    _add_device_options(devices)
    devices.add_argument("--json", action="store_true", help="print JSON instead of text")

    idle = sub.add_parser("idle", help="measure the idle power baseline (run nothing meanwhile)")
    _add_device_options(idle)
    _add_rate(idle)
    idle.add_argument("--seconds", type=float, default=30.0, help="how long to measure (default 30)")
    idle.add_argument("-o", "--output", help="write the baseline as JSON (for run --idle)")
    idle.add_argument("--allow-busy", action="store_true",
                      help="keep a baseline taken while the CPUs were busy (flagged), instead of refusing it")

    run = sub.add_parser("run", help="measure a whole command: energy-meter run -- CMD ARGS...")
    _add_device_options(run)
    _add_rate(run)
    run.add_argument("-o", "--output", default="energy.json",
                     help="result JSON (default energy.json); written even if the command fails")
    run.add_argument("--csv", help="also write the result as CSV")
    run.add_argument("--overwrite", action="store_true",
                     help="replace existing output files (by default an existing one is an error)")
    run.add_argument("--allow-busy", action="store_true",
                     help="use an idle baseline taken while the CPUs were busy (flagged in the result)")
    carbon = run.add_mutually_exclusive_group()
    carbon.add_argument("--carbon-intensity", type=float, metavar="G_PER_KWH",
                        help="grid carbon intensity in gCO2e/kWh, for carbon figures")
    carbon.add_argument("--region", metavar="ISO3",
                        help="grid carbon intensity from the shipped yearly table, by country "
                             "code (e.g. FRA; `energy-meter regions` lists them)")
    run.add_argument("--prometheus", type=_port, metavar="PORT",
                     help="serve live power as Prometheus metrics on PORT while the command runs")
    run.add_argument("--prometheus-addr", default="127.0.0.1", metavar="ADDR",
                     help="address for --prometheus (default 127.0.0.1, loopback only)")
    group = run.add_mutually_exclusive_group()
    group.add_argument("--idle", metavar="IDLE.json", help="idle baseline from `energy-meter idle -o`")
    group.add_argument("--idle-seconds", type=float, metavar="N",
                       help="measure the idle baseline for N seconds before the command")
    run.add_argument("--checkpoint", type=float, default=60.0, metavar="S",
                     help="rewrite the partial result every S seconds (default 60)")
    run.add_argument("cmd", nargs=argparse.REMAINDER, help="the command, after --")

    show = sub.add_parser("show", help="print the table of a result JSON (run, window or JSONL)")
    show.add_argument("result")

    sub.add_parser("regions", help="list the shipped grid carbon intensities (for run --region)")

    plot = sub.add_parser("plot", help="draw the power trace of a run result (needs matplotlib)")
    plot.add_argument("result")
    plot.add_argument("-o", "--output", help="PNG path (default: RESULT with .png)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``energy-meter`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return _COMMANDS[args.command](args, parser)
    except BrokenPipeError:
        # the reader went away (`energy-meter show r.json | head`): not an error of ours.
        # Point stdout at devnull so the interpreter's final flush does not fail again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, as a shell reports a command killed by it
    except EnergyMeterError as err:
        print(f"energy-meter: error: {err}", file=sys.stderr)
        return 2
    except ImportError as err:
        print(f"energy-meter: error: {err}", file=sys.stderr)
        return 2


def _cmd_devices(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    meter = _meter(args)
    info = meter.devices()
    meter.discovery.close()
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    print(describe_devices(info))
    return 0


def describe_devices(info: dict[str, Any]) -> str:
    """Human summary of :meth:`EnergyMeter.devices`, ending with a plain-words verdict."""
    lines = ["Measured here:"]
    w = max([8, *(len(e["device"]) for e in info["sources"] + info["unavailable"])])
    for src in info["sources"]:
        lines.append(f"  {src['device']:<{w}} {src['quantity']:<11} {src['provenance']:<10} {src['name']}")
        lines.append(f"  {'':<{w}} {src['method']}")
        lines += [f"  {'':<{w}} note: {note}" for note in src["notes"]]
    lines.append("Not measurable here:" if info["unavailable"] else "Not measurable here: nothing")
    for entry in info["unavailable"]:
        lines.append(f"  {entry['device']:<{w}} {entry['name']}: {entry['reason']}")
        if entry["fix"]:
            lines.append(f"  {'':<{w}} fix: {entry['fix']}")
    lines += [f"note: {note}" for note in info["notes"]]
    energy = [s for s in info["sources"] if s["quantity"] == "energy"]
    gpus = [s for s in energy if s["kind"] == "gpu"]
    rapl = [s for s in energy if s["kind"] in ("cpu", "dram") and s["provenance"] == "counter"]
    estimated = [s for s in energy if s["provenance"] == Provenance.ESTIMATED.value]
    verdict = [
        f"{len(gpus)} GPU(s) measured" if gpus else "no GPU measured",
        f"RAPL: {len(rapl)} zone(s)" if rapl else "no RAPL",
    ]
    if estimated:
        verdict.append("CPU figures are estimates, not measurements")
    lines.append("Summary: " + "; ".join(verdict) + ".")
    return "\n".join(lines)


def _cmd_idle(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    if args.output:
        check_writable(args.output)
    with _meter(args) as meter:
        try:
            baseline = meter.measure_idle(args.seconds, refuse_busy=not args.allow_busy)
        except BusyBaselineError as err:
            _print_baseline(err.baseline)
            raise
    _print_baseline(baseline)
    if args.output:
        write_json(baseline.to_dict(), args.output)
        print(f"written to {args.output}")
    return 0


def _print_baseline(baseline: IdleBaseline) -> None:
    util = baseline.cpu_utilization_pct
    busy = "" if util is None else f" (CPUs {util:.1f} % busy meanwhile)"
    print(f"idle power over {baseline.duration_s:.1f} s{busy}:")
    for device, figure in baseline.power_w.items():
        value = format_quantity(figure.value, "W")
        print(f"  {device:<8} {value:>10}  {figure.provenance.value}"
              + (f" ({figure.note})" if figure.note else ""))
    for note in baseline.notes:
        print(f"warning: {note}", file=sys.stderr)


def _cmd_run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    command = args.cmd[1:] if args.cmd[:1] == ["--"] else args.cmd
    if not command:
        parser.error("run needs a command: energy-meter run [options] -- CMD ARGS...")
    for path in (args.output, args.csv):
        if path is None:
            continue
        check_writable(path)
        if Path(path).exists() and not args.overwrite:
            raise OutputError(
                f"{path} exists and would be overwritten: pass --overwrite, or choose another "
                "file with -o/--csv"
            )
    if args.carbon_intensity is not None:
        carbon: GridIntensity | None = GridIntensity.given(args.carbon_intensity)
    else:
        carbon = region_intensity(args.region) if args.region else None
    idle = IdleBaseline.load(args.idle) if args.idle else None
    if idle is not None and idle.busy_reason() and not args.allow_busy:
        raise BusyBaselineError(
            f"{args.idle}: {idle.busy_reason()}. Measure it again on a quiet machine, or pass "
            "--allow-busy to use it anyway", idle,
        )
    meter = _meter(args, idle)
    outcome = run_command(command, meter, args.output, idle_seconds=args.idle_seconds,
                          checkpoint_s=args.checkpoint, refuse_busy_idle=not args.allow_busy,
                          carbon=carbon, prometheus_port=args.prometheus,
                          prometheus_addr=args.prometheus_addr)
    if args.csv:
        write_csv([outcome.result], args.csv)
    print(format_table([outcome.result]), file=sys.stderr)
    if outcome.document["carbon"] is not None:
        print(format_carbon(outcome.document["carbon"]), file=sys.stderr)
    print(f"command {outcome.status} (exit {outcome.exit_code}); result written to {args.output}",
          file=sys.stderr)
    if outcome.document["error"]:
        print(f"energy-meter: error: {outcome.document['error']}", file=sys.stderr)
    return outcome.exit_code


def load_results(path: str) -> list[WindowResult]:
    """Window results from a run document, a window document, or a JSONL of window documents."""
    try:
        text = Path(path).read_text()
    except OSError as err:
        raise ResultFormatError(f"cannot read {path}: {err.strerror or err}") from err
    try:
        docs = [json.loads(text)]
    except json.JSONDecodeError:
        try:
            docs = [json.loads(line) for line in text.splitlines() if line.strip()]
        except json.JSONDecodeError as err:
            raise ResultFormatError(f"{path} is neither JSON nor JSONL: {err}") from err
    results = []
    for doc in docs:
        if not isinstance(doc, dict):
            raise ResultFormatError(f"{path} holds no energy-meter result")
        results.append(WindowResult.from_dict(doc["result"] if doc.get("format") == RUN_FORMAT else doc))
    return results


def _cmd_show(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    print(format_table(load_results(args.result)))
    doc = read_json(args.result) if args.result.endswith(".json") else None
    if isinstance(doc, dict) and doc.get("format") == RUN_FORMAT and doc.get("carbon"):
        print(format_carbon(doc["carbon"]))
    return 0


def format_carbon(doc: dict[str, Any]) -> str:
    """One line of a run document's ``carbon`` part."""
    gross, net = doc["gross_gco2e"], doc["net_gco2e"]
    text = "-" if gross["value"] is None else f"{gross['value']:.4g} gCO2e"
    if net["value"] is not None:
        text += f" (net of idle: {net['value']:.4g} gCO2e)"
    intensity = doc["intensity"]
    return f"carbon: {text}, at {intensity['g_per_kwh']:g} gCO2e/kWh ({intensity['source']})"


def _cmd_regions(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    for code, entry in regions().items():
        print(f"{code}  {entry['g_per_kwh']:>8.1f} gCO2e/kWh  {entry['year']}  {entry['country']}")
    return 0


def _cmd_plot(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from energy_meter.plot import plot_run

    doc = read_json(args.result)
    output = args.output or str(args.result).rsplit(".", 1)[0] + ".png"
    print(f"written to {plot_run(doc, output)}")
    return 0


_COMMANDS = {
    "devices": _cmd_devices,
    "idle": _cmd_idle,
    "run": _cmd_run,
    "show": _cmd_show,
    "regions": _cmd_regions,
    "plot": _cmd_plot,
}


if __name__ == "__main__":
    sys.exit(main())
