"""Report plots (matplotlib, the ``plots`` extra; without it reports skip plots and say so).

- ``advancement_hist.png``: task advancement per episode, one panel per agent and
  setting, one bar per possible sub-task count: the paper's bimodal E2E-VLA finding
  (many episodes stop after sub-task 4 of 14, most others finish) is only visible so.
- ``success_vs_blocks.png``: success rate (Wilson 95 % interval) against the number of
  blocks for the full-game settings, one line per agent.
- ``power_traces.png``: power per device over each run segment (from the segment
  records), one panel per agent and setting.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hanoi_env.benchmark.report.stats import rate_ci

__all__ = ["advancement_histograms", "power_traces", "success_vs_blocks", "write_plots"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def advancement_histograms(groups: Sequence[Any], path: Path) -> Path:
    plt = _pyplot()
    from matplotlib.ticker import MaxNLocator

    agents = list(dict.fromkeys(g.label for g in groups))
    keys = list(dict.fromkeys(g.task_group for g in groups))
    fig, axes = plt.subplots(len(agents), len(keys), figsize=(3.2 * len(keys), 2.4 * len(agents)),
                             squeeze=False, sharex=True)
    index = {(g.label, g.task_group): g for g in groups}
    for i, a in enumerate(agents):
        for j, k in enumerate(keys):
            ax = axes[i][j]
            g = index.get((a, k))
            if g is None or not g.episodes:
                ax.set_axis_off()
                continue
            totals = {r["subtasks_total"] for r in g.episodes}
            total = max(totals) if totals else 1
            counts = [0] * (total + 1)
            fractions = []
            for r in g.episodes:
                fractions.append(r["advancement"])
                if len(totals) == 1:
                    counts[r["subtasks_completed"]] += 1
            if len(totals) == 1:  # one bar per sub-task count
                ax.bar([c / total * 100 for c in range(total + 1)], counts, width=80 / max(total, 1), color="tab:blue")
            else:
                ax.hist([f * 100 for f in fractions], bins=10, range=(0, 100), color="tab:blue")
            ax.yaxis.set_major_locator(MaxNLocator(integer=True))
            ax.set_title(f"{a}\n{k} (n={len(g.episodes)})", fontsize=8)
            ax.set_xlim(-5, 105)
            if i == len(agents) - 1:
                ax.set_xlabel("task advancement (%)", fontsize=8)
            if j == 0:
                ax.set_ylabel("episodes", fontsize=8)
            ax.tick_params(labelsize=7)
    return _save_figure(plt, fig, path)


def success_vs_blocks(groups: Sequence[Any], path: Path) -> Path | None:
    full = [g for g in groups if g.setting.get("task") == "hanoi" and g.episodes]
    if not full:
        return None
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(4.5, 3.2))
    series: dict[str, list[tuple[int, Any]]] = {}
    for g in full:
        label = g.label if g.setting.get("start", "tower") == "tower" else f"{g.label}, {g.setting['start']} start"
        if g.seed_set != "dev":
            label += f", {g.seed_set} seeds"
        est = rate_ci(sum(bool(r["success"]) for r in g.episodes), len(g.episodes))
        series.setdefault(label, []).append((int(g.setting["n_blocks"]), est))
    for label, pts in series.items():
        pts.sort(key=lambda p: p[0])
        xs = [p[0] for p in pts]
        ys = [p[1].value * 100 for p in pts]
        err = [[(p[1].value - p[1].low) * 100 for p in pts], [(p[1].high - p[1].value) * 100 for p in pts]]
        ax.errorbar(xs, ys, yerr=err, marker="o", capsize=3, label=label)
    ax.set_xlabel("blocks")
    ax.set_ylabel("success (%)")
    ax.set_ylim(-5, 105)
    ax.set_xticks(sorted({x for pts in series.values() for x, _ in pts}))
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return _save_figure(plt, fig, path)


def power_traces(groups: Sequence[Any], path: Path) -> Path | None:
    panels = []
    for g in groups:
        traces = [s["power_trace"] for s in g.segments if s.get("power_trace")]
        if traces:
            panels.append((g, traces))
    if not panels:
        return None
    plt = _pyplot()
    fig, axes = plt.subplots(len(panels), 1, figsize=(7, 2.2 * len(panels)), squeeze=False)
    for ax, (g, traces) in zip(axes[:, 0], panels, strict=True):
        offset = 0.0
        for trace in traces:
            end = offset
            for device, tr in sorted(trace.items()):
                ax.plot([offset + t for t in tr["t"]], tr["power_w"], lw=0.8, label=device if offset == 0 else None)
                end = max(end, offset + (tr["t"][-1] if tr["t"] else 0.0))
            offset = end
        ax.set_title(f"{g.label} on {g.task_group}", fontsize=8)
        ax.set_ylabel("power (W)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1][0].set_xlabel("time in run segments (s)", fontsize=8)
    return _save_figure(plt, fig, path)


def write_plots(groups: Sequence[Any], out: Path) -> tuple[list[Path], str | None]:
    """All plots under ``out``; returns the files and a note (e.g. why some are missing)."""
    try:
        _pyplot()
    except ImportError:
        return [], "matplotlib is not installed (pip install 'hanoi-env[plots]'); no plots written"
    files = [advancement_histograms(groups, out / "advancement_hist.png")]
    notes = []
    p = success_vs_blocks(groups, out / "success_vs_blocks.png")
    if p is None:
        notes.append("no full-game setting: no success-vs-blocks plot")
    else:
        files.append(p)
    p = power_traces(groups, out / "power_traces.png")
    if p is None:
        notes.append("no power trace recorded (energy-meter missing or disabled): no power-trace plot")
    else:
        files.append(p)
    return files, "; ".join(notes) or None


def _save_figure(plt: Any, fig: Any, path: Path) -> Path:
    """Lay out, write at 120 dpi and close ``fig``; returns ``path``."""
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
