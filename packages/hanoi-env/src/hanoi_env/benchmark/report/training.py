"""Table I: training time and energy from energy-meter documents (``--training``)."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from hanoi_env.benchmark.errors import ResultsFormatError, UsageError
from hanoi_env.benchmark.report.aggregate import PROVENANCE_TAG
from hanoi_env.benchmark.report.paper import PAPER_AGENTS, PAPER_TRAINING
from hanoi_env.benchmark.report.tables import Table


def _load_energy_doc(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ResultsFormatError(f"cannot read energy-meter JSON {path}: {err}") from err
    if not isinstance(doc, dict):
        raise ResultsFormatError(f"{path}: not an energy-meter document")
    fmt = doc.get("format")
    if fmt == "energy-meter-run":
        window = doc.get("result")
        if not isinstance(window, dict):
            raise ResultsFormatError(
                f"{path}: energy-meter run document without a result (status {doc.get('status')!r})"
            )
    elif fmt == "energy-meter-window":
        window = doc
    else:
        raise ResultsFormatError(
            f"{path}: expected an energy-meter-run or energy-meter-window document, found format {fmt!r}"
        )
    if doc.get("version") != 1 or window.get("version") != 1:
        raise ResultsFormatError(f"{path}: energy-meter format version {doc.get('version')!r} is not supported (1 is)")
    return {"path": str(path), "status": doc.get("status", "completed"), "window": window}


def _fmt_duration(seconds: float) -> str:
    """``36s``, ``6m 47s`` under ten minutes; whole minutes above (``34m``, ``2h 5m``, the paper's)."""
    if seconds < 59.5:
        return f"{seconds:.0f}s"
    if seconds < 600:
        m, sec = divmod(round(seconds), 60)
        return f"{m}m {sec}s" if sec else f"{m}m"
    m = round(seconds / 60)
    d, rem = divmod(m, 1440)
    h, mm = divmod(rem, 60)
    if d:
        return f"{d}d {h}h {mm}m"
    if h:
        return f"{h}h {mm}m"
    return f"{mm}m" if mm else f"{seconds:.0f}s"


def _fig_cell(fig: Mapping[str, Any] | None, scale: float, digits: int) -> str:
    if not fig or fig.get("value") is None:
        return "n/a"
    value = fig["value"] * scale
    text = f"{value:.{digits}f}"
    if value and abs(value) < 10 ** -digits * 10:  # e.g. 279 J in MJ: two significant figures, not 0.000
        text = f"{value:.{1 - math.floor(math.log10(abs(value)))}f}"
    if fig.get("approximate"):
        text = "~" + text
    return text + PROVENANCE_TAG.get(fig.get("provenance", ""), "")


def parse_training_args(items: Sequence[str]) -> list[tuple[str, Path]]:
    """``LABEL=FILE`` or ``FILE`` (label: the file name without extension)."""
    out = []
    for item in items:
        label, sep, path = item.partition("=")
        if not sep:
            label, path = Path(item).stem, item
        if not label or not path:
            raise UsageError(f"--training expects LABEL=FILE or FILE, got {item!r}")
        out.append((label, Path(path)))
    return out


def check_training(entries: Sequence[tuple[str, Path]]) -> None:
    """Raise :class:`ResultsFormatError` for a ``--training`` file that Table I could not read."""
    for _, path in entries:
        _load_energy_doc(Path(path))


_WEAKEST_FIRST = ("unavailable", "estimated", "integrated", "counter")  # weakest first


def _sum_figures(figs: Sequence[Mapping[str, Any] | None]) -> dict[str, Any] | None:
    """One figure for the sum of ``figs`` (None unless every one has a value); its provenance
    is the weakest of theirs (an estimate plus a counter reading is an estimate)."""
    if not figs or any(not f or f.get("value") is None for f in figs):
        return next((dict(f) for f in figs if f and f.get("value") is None), None)
    provenance = min((f.get("provenance", "unavailable") for f in figs),
                     key=lambda p: _WEAKEST_FIRST.index(p) if p in _WEAKEST_FIRST else 0)
    return {"value": sum(float(f["value"]) for f in figs), "unit": figs[0].get("unit"), "provenance": provenance,
            "approximate": any(bool(f.get("approximate")) for f in figs)}


def _combine_sessions(docs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """One training measured in several sessions (a resumed fine-tuning: ``training_energy.json``,
    ``training_energy.session2.json``, ...): durations and energies add up, mean powers are
    the total energy over the total time, utilisation is weighted by each session's time."""
    if len(docs) == 1:
        return docs[0]
    windows = [d["window"] for d in docs]
    duration = sum(float(w["duration_s"]) for w in windows)
    totals: dict[str, Any] = {}
    for kind in ("gpu", "cpu", "all"):
        energy = _sum_figures([w.get("totals", {}).get(kind, {}).get("energy_j") for w in windows])
        power = None
        if energy is not None:
            power = dict(energy)
            if energy.get("value") is not None:
                power.update(value=energy["value"] / duration if duration else None, unit="W")
        totals[kind] = {"energy_j": energy, "mean_power_w": power}
    utilization: dict[str, Any] = {}
    for key in {k for w in windows for k in w.get("utilization", {})}:
        figs = [w.get("utilization", {}).get(key) for w in windows]
        if all(f and f.get("value") is not None for f in figs) and duration:
            value = sum(float(f["value"]) * float(w["duration_s"]) for f, w in zip(figs, windows, strict=True))
            utilization[key] = {**figs[0], "value": value / duration}
    notes = [f"{len(docs)} sessions added up: {', '.join(d['path'] for d in docs)}"]
    notes += [n for w in windows for n in w.get("notes", [])]
    statuses = {d["status"] for d in docs}
    return {"path": " + ".join(d["path"] for d in docs),
            "status": "completed" if statuses == {"completed"} else ", ".join(sorted(statuses)),
            "window": {"duration_s": duration, "totals": totals, "utilization": utilization, "notes": notes}}


def training_table(entries: Sequence[tuple[str, Path]], paper: bool = False) -> tuple[Table, list[dict[str, Any]]]:
    """Table I from energy-meter documents, one column per label; documents given under one
    label are the sessions of one training and add up (:func:`_combine_sessions`)."""
    grouped: dict[str, list[dict[str, Any]]] = {}
    for label, path in entries:
        grouped.setdefault(label, []).append(_load_energy_doc(path))
    docs = [(label, _combine_sessions(group)) for label, group in grouped.items()]
    labels = [label for label, _ in docs]
    metrics: dict[str, list[str]] = {k: [] for k in PAPER_TRAINING}
    records = []
    notes = ["Gross energy (idle included). (est.) = estimated, (int.) = integrated polled power, "
             "no tag = hardware counter; n/a = not measured (see the energy-meter document's notes)."]
    for label, d in docs:
        w = d["window"]
        totals = w.get("totals", {})
        gpu, cpu, tot = totals.get("gpu", {}), totals.get("cpu", {}), totals.get("all", {})
        util = w.get("utilization", {})
        gpu_utils = [f["value"] for k, f in util.items() if k.startswith("gpu:") and f.get("value") is not None]
        cpu_util = util.get("cpu:all")
        cells = {
            "Time": _fmt_duration(float(w["duration_s"])),
            "GPU mean util. (%)": f"{sum(gpu_utils) / len(gpu_utils):.1f}" if gpu_utils else "n/a",
            "GPU mean power (W)": _fig_cell(gpu.get("mean_power_w"), 1.0, 1),
            "GPU energy (MJ)": _fig_cell(gpu.get("energy_j"), 1e-6, 3),
            "CPU mean util. (%)": _fig_cell(cpu_util, 1.0, 2) if cpu_util else "n/a",
            "CPU mean power (W)": _fig_cell(cpu.get("mean_power_w"), 1.0, 1),
            "CPU energy (MJ)": _fig_cell(cpu.get("energy_j"), 1e-6, 3),
            "Total energy (MJ)": _fig_cell(tot.get("energy_j"), 1e-6, 3),
        }
        for k in metrics:
            metrics[k].append(cells[k])
        if d["status"] != "completed":
            notes.append(f"{label}: the energy-meter run's status is {d['status']!r} ({d['path']})")
        for k, fig in (("gpu_energy_j", gpu.get("energy_j")), ("cpu_energy_j", cpu.get("energy_j")),
                       ("total_energy_j", tot.get("energy_j"))):
            records.append({"agent": label, "metric": k, "unit": "J", "value": (fig or {}).get("value"),
                            "provenance": (fig or {}).get("provenance"), "source": d["path"]})
        records.append({"agent": label, "metric": "duration", "unit": "s", "value": w["duration_s"],
                        "source": d["path"]})
        for note in w.get("notes", []):
            notes.append(f"{label}: {note}")
    columns = labels + ([f"{a} (paper)" for a in PAPER_AGENTS] if paper else [])

    def row(metric: str) -> tuple[str, list[str]]:
        return metric, metrics[metric] + (list(PAPER_TRAINING[metric]) if paper else [])

    groups = [
        ("", [row("Time")]),
        ("GPU", [row("GPU mean util. (%)"), row("GPU mean power (W)"), row("GPU energy (MJ)")]),
        ("CPU", [row("CPU mean util. (%)"), row("CPU mean power (W)"), row("CPU energy (MJ)")]),
        ("", [row("Total energy (MJ)")]),
    ]
    return Table("Table I: training energy", columns, groups, list(dict.fromkeys(notes)), group_header="",
                 metric_header="Metric"), records
