"""Power trace of a run result as a PNG (needs the ``plot`` extra: matplotlib)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from energy_meter.errors import OutputError, ResultFormatError
from energy_meter.report import check_writable


def plot_run(doc: Mapping[str, Any], output: Path | str) -> Path:
    """Draw each device's power over time, with its idle power as a dashed line."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:
        raise ImportError("plotting needs matplotlib: pip install 'energy-meter[plot]'") from err
    trace = doc.get("power_trace")
    if not isinstance(trace, Mapping) or not trace:
        raise ResultFormatError(
            "this document has no power trace (write one with `energy-meter run --output`)"
        )
    output = check_writable(output)
    idle = (doc.get("idle") or {}).get("power_w", {})
    provenance = {d["device"]: d["energy_j"]["provenance"] for d in doc["result"]["devices"]}
    fig, ax = plt.subplots(figsize=(9, 4))
    for device, series in trace.items():
        label = f"{device} ({provenance.get(device, '?')})"
        (line,) = ax.plot(series["t"], series["power_w"], label=label, linewidth=1)
        idle_w = (idle.get(device) or {}).get("value")
        if idle_w is not None:
            ax.axhline(idle_w, color=line.get_color(), linestyle="--", linewidth=0.8,
                       label=f"{device} idle")
    ax.set_xlabel("time since start (s)")
    ax.set_ylabel("power (W)")
    ax.set_title(" ".join(doc.get("command", [])) or "energy-meter run", fontsize=9)
    peak = max((max(s["power_w"], default=0.0) for s in trace.values()), default=0.0)
    ax.set_ylim(0, max(peak, *(v.get("value") or 0.0 for v in idle.values()), 1e-3) * 1.15)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    try:
        fig.savefig(output, dpi=120)
    except OSError as err:
        raise OutputError(f"cannot write {output}: {err.strerror or err}") from err
    finally:
        plt.close(fig)
    return output
