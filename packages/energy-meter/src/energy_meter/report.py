"""Output: a summary table for people, JSON / JSONL / CSV files for programs."""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from energy_meter.errors import OutputError, ResultFormatError
from energy_meter.provenance import Provenance
from energy_meter.result import Figure, WindowResult

_PREFIXES = ((1e9, "G"), (1e6, "M"), (1e3, "k"), (1.0, ""), (1e-3, "m"))


def format_quantity(value: float | None, unit: str) -> str:
    """``68500000, "J"`` -> ``"68.5 MJ"``; None -> ``"-"``."""
    if value is None:
        return "-"
    if unit == "%":
        return f"{value:.1f} %"
    magnitude = abs(value)
    for factor, prefix in _PREFIXES:
        if magnitude >= factor or factor == 1e-3:
            return f"{value / factor:.3g} {prefix}{unit}"
    return f"{value:.3g} {unit}"


def format_figure(figure: Figure) -> str:
    """The value with a leading ``~`` when approximate."""
    text = format_quantity(figure.value, figure.unit)
    return f"~{text}" if figure.approximate and figure.available else text


def _label(figure: Figure, footnotes: dict[str, int]) -> str:
    label = figure.provenance.value
    if figure.provenance is Provenance.UNAVAILABLE and figure.note:
        number = footnotes.setdefault(figure.note, len(footnotes) + 1)
        label += f" [{number}]"
    return label


def format_table(results: Sequence[WindowResult]) -> str:
    """A fixed-width table: one row per device and per total, for each window."""
    header = ("window", "device", "energy", "idle", "net", "mean power", "util", "provenance")
    rows: list[tuple[str, ...]] = []
    footnotes: dict[str, int] = {}
    notes: dict[str, None] = {}
    for result in results:
        util_cpu = result.utilization.get("cpu:all")
        for dev in result.devices:
            util = result.utilization.get(dev.device)
            rows.append((
                result.name, dev.device, format_figure(dev.energy_j), format_figure(dev.idle_energy_j),
                format_figure(dev.net_energy_j), format_figure(dev.mean_power_w),
                format_figure(util) if util else "", _label(dev.energy_j, footnotes),
            ))
        for kind, total in result.totals.items():
            if kind == "dram" and not (total.devices or total.excluded):
                continue
            util = util_cpu if kind == "cpu" else None
            label = _label(total.energy_j, footnotes)
            if total.excluded:
                label += " (incomplete)"
            rows.append((
                result.name, f"total {kind}", format_figure(total.energy_j),
                format_figure(total.idle_energy_j), format_figure(total.net_energy_j),
                format_figure(total.mean_power_w), format_figure(util) if util else "", label,
            ))
        for note in result.notes:
            notes[note] = None
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip()
             for row in [header, *rows]]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines += [f"[{n}] {reason}" for reason, n in footnotes.items()]
    lines += [f"note: {note}" for note in notes]
    lines.append("~ approximate (see the JSON notes); idle and net need an idle baseline")
    return "\n".join(lines)


def check_writable(path: Path | str) -> Path:
    """Raise :class:`OutputError` now if ``path`` cannot be written (before a long run)."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise OutputError(f"cannot write {path}: it is a directory")
    if not parent.is_dir():
        raise OutputError(f"cannot write {path}: directory {parent} does not exist")
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputError(f"cannot write {path}: permission denied")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write {path}: directory {parent} is not writable")
    return path


def write_text(path: Path | str, text: str) -> Path:
    """Write ``text`` atomically (temp file + rename); :class:`OutputError` on failure."""
    path = check_writable(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        with os.fdopen(fd, "w") as handle:
            handle.write(text)
        os.replace(tmp, path)
    except OSError as err:
        raise OutputError(f"cannot write {path}: {err.strerror or err}") from err
    return path


def write_json(doc: Mapping[str, Any], path: Path | str) -> Path:
    """Write one JSON document (no NaN allowed)."""
    return write_text(path, json.dumps(doc, indent=2, allow_nan=False) + "\n")


def append_jsonl(doc: Mapping[str, Any], path: Path | str) -> Path:
    """Append one JSON document as a line."""
    path = check_writable(path)
    try:
        with path.open("a") as handle:
            handle.write(json.dumps(doc, allow_nan=False) + "\n")
    except OSError as err:
        raise OutputError(f"cannot write {path}: {err.strerror or err}") from err
    return path


def read_json(path: Path | str) -> Any:
    """A JSON document from ``path``; :class:`ResultFormatError` if unreadable or not JSON."""
    try:
        return json.loads(Path(path).read_text())
    except OSError as err:
        raise ResultFormatError(f"cannot read {path}: {err.strerror or err}") from err
    except json.JSONDecodeError as err:
        raise ResultFormatError(f"{path} is not JSON: {err}") from err


CSV_FIGURES = ("energy_j", "idle_energy_j", "net_energy_j", "mean_power_w", "idle_power_w")
CSV_HEADER = (
    "window", "started_at", "duration_s", "row", "kind", "complete",
    *(f"{key}{suffix}" for key in CSV_FIGURES for suffix in ("", "_provenance", "_approximate")),
    "utilization_pct", "utilization_provenance", "note",
)


def _csv_cells(figure: Figure | None) -> list[Any]:
    if figure is None:
        return ["", "", ""]
    return ["" if figure.value is None else figure.value, figure.provenance.value, figure.approximate]


def csv_rows(results: Iterable[WindowResult]) -> list[list[Any]]:
    """One row per device and per total of each window, columns :data:`CSV_HEADER`."""
    rows = []
    for result in results:
        base = [result.name, result.started_at, result.duration_s]
        for dev in result.devices:
            util = result.utilization.get(dev.device) or (
                result.utilization.get("cpu:all") if dev.device == "cpu:all" else None
            )
            cells = [c for key in CSV_FIGURES for c in _csv_cells(getattr(dev, key))]
            rows.append([*base, dev.device, dev.kind, "", *cells, *_csv_cells(util)[:2],
                         dev.energy_j.note or ""])
        for kind, total in result.totals.items():
            util = result.utilization.get("cpu:all") if kind == "cpu" else None
            cells = [c for key in CSV_FIGURES for c in _csv_cells(getattr(total, key))]
            rows.append([*base, f"total:{kind}", kind, total.complete, *cells,
                         *_csv_cells(util)[:2], "; ".join(total.excluded)])
    return rows


def write_csv(results: Iterable[WindowResult], path: Path | str) -> Path:
    """Write :func:`csv_rows` with a header."""
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(CSV_HEADER)
    writer.writerows(csv_rows(results))
    return write_text(path, buffer.getvalue())
