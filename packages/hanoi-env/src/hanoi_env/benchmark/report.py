"""Reports from results files: the paper's Table II, terminations, and Table I (training).

``hanoi-bench report RESULTS... --out DIR`` writes, under DIR:

- ``table2.md``, ``table2.tex``, ``table2.csv``: per setting and agent, success rate,
  task advancement, episode duration, episode energy and mean GPU/CPU/total power, each
  with a 95 % interval (:mod:`hanoi_env.benchmark.stats`), plus an "All settings" power
  block as in the paper;
- ``terminations.md``/``.csv``: how episodes ended;
- ``training.md``/``.tex``/``.csv`` (with ``--training``): Table I from energy-meter
  JSON documents (``energy-meter run`` output or a window document);
- ``report.md``: all of it, with the plots of :mod:`hanoi_env.benchmark.plots`.

Files of the same agent and setting are merged (e.g. shards run on several machines)
when their headers agree; an episode index present twice is an error. All files of one
report must share one evaluation protocol (:mod:`hanoi_env.benchmark.protocols`); Table
II names it in its title and notes.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hanoi_env.benchmark.errors import ProtocolMismatchError, ResultsFormatError, UsageError
from hanoi_env.benchmark.paper import PAPER_AGENTS, PAPER_TABLE2, PAPER_TRAINING
from hanoi_env.benchmark.protocols import describe_protocol
from hanoi_env.benchmark.results import (
    ResultsFile,
    header_differences,
    iter_result_paths,
    protocol_name,
    read_results,
)
from hanoi_env.benchmark.runner import TERMINATIONS
from hanoi_env.benchmark.settings import SETTINGS
from hanoi_env.benchmark.stats import Estimate, mean_ci, rate_ci
from hanoi_env.benchmark.tables import Table, to_latex, to_markdown, write_csv

__all__ = [
    "Group",
    "GroupStats",
    "ReportOutput",
    "group_stats",
    "load_groups",
    "table2",
    "training_table",
    "write_report",
]

_PROVENANCE_ORDER = ["counter", "integrated", "estimated", "unavailable"]
_PROVENANCE_TAG = {"counter": "", "integrated": " (int.)", "estimated": " (est.)"}


# -- loading ---------------------------------------------------------------------------------


@dataclass
class Group:
    """All episodes of one agent on one setting (from one or more results files)."""

    label: str
    agent: str
    privileged: bool
    key: str
    setting: dict[str, Any]
    expected: int
    files: list[ResultsFile] = field(default_factory=list)
    episodes: list[dict[str, Any]] = field(default_factory=list)

    @property
    def segments(self) -> list[dict[str, Any]]:
        return [s for f in self.files for s in f.segments]

    @property
    def protocol(self) -> dict[str, Any]:
        """The evaluation protocol the group's episodes ran under (header ``protocol``)."""
        return self.files[0].header["protocol"]


def _setting_order(key: str) -> tuple[int, str]:
    name, _, start = key.partition("-")
    names = list(SETTINGS)
    return (names.index(name) if name in names else len(names), start)


def check_one_protocol(files: Sequence[ResultsFile]) -> None:
    """Refuse results of different evaluation protocols in one report (names each protocol's files)."""
    by_name: dict[str, list[str]] = {}
    for rf in files:
        by_name.setdefault(protocol_name(rf.header), []).append(str(rf.path))
    if len(by_name) > 1:
        listing = "; ".join(f"{name!r}: {', '.join(paths[:3])}{' ...' if len(paths) > 3 else ''}"
                            for name, paths in by_name.items())
        raise ProtocolMismatchError(
            f"results of different evaluation protocols cannot share a report ({listing}); "
            "report each protocol separately"
        )


def load_groups(paths: Iterable[Path | str]) -> list[Group]:
    """Read results files (and ``*.jsonl`` in folders) and group them by agent and setting."""
    found = iter_result_paths(paths)
    if not found:
        raise UsageError("no results files given (pass .jsonl files or folders holding them)")
    files = [read_results(p) for p in found]
    check_one_protocol(files)
    groups: dict[tuple[str, str], Group] = {}
    for rf in files:
        path, h = rf.path, rf.header
        k = (h["agent"]["label"], h["key"])
        if k not in groups:
            groups[k] = Group(k[0], h["agent"]["name"], bool(h["agent"].get("privileged")), h["key"],
                              h["setting"], h["episodes"])
        g = groups[k]
        if g.files:
            diffs = header_differences(g.files[0].header, h)
            if diffs:
                raise ResultsFormatError(
                    f"{path} and {g.files[0].path} are both {k[0]} on {k[1]} but were run differently: "
                    + "; ".join(diffs)
                )
            clash = {r["episode"] for r in g.episodes} & rf.done
            if clash:
                raise ResultsFormatError(
                    f"{path} repeats episode(s) {sorted(clash)[:10]} of {g.files[0].path} ({k[0]} on {k[1]})"
                )
        g.files.append(rf)
        g.episodes.extend(rf.episodes)
    for g in groups.values():
        g.episodes.sort(key=lambda r: r["episode"])
    return sorted(groups.values(), key=lambda g: (g.privileged, _setting_order(g.key), g.label))


# -- statistics ------------------------------------------------------------------------------


@dataclass
class Measured:
    """A mean with its interval and where the numbers came from."""

    estimate: Estimate
    provenance: str | None = None  # weakest provenance of the parts, None when unavailable
    approximate: bool = False
    share: bool = False  # a per-episode share of a concurrent segment's energy
    reason: str | None = None  # why unavailable


def _weakest(provs: Iterable[str]) -> str:
    return max(provs, key=lambda p: _PROVENANCE_ORDER.index(p) if p in _PROVENANCE_ORDER else 3)


def _episode_figure(rows: Sequence[Mapping[str, Any]], key: str, scale: float) -> Measured:
    values, provs, approx, reasons = [], [], False, []
    for r in rows:
        e = r.get("energy") or {}
        fig = e.get(key) if e.get("available") else None
        if fig and fig.get("value") is not None:
            values.append(fig["value"] * scale)
            provs.append(fig["provenance"])
            approx = approx or bool(fig.get("approximate"))
        else:
            reasons.append((fig or {}).get("note") or e.get("reason") or "not measured")
    if not values:
        return Measured(Estimate(None, None, None, 0), reason="; ".join(dict.fromkeys(reasons)) or "not measured")
    return Measured(mean_ci(values, lower=0.0), _weakest(provs), approx,
                    reason=None if not reasons else f"{len(reasons)} episode(s) without it")


def _segment_share(segments: Sequence[Mapping[str, Any]], key: str, per_episode: bool, scale: float) -> Measured | None:
    """Energy per episode (or mean power) of concurrent segments, when episodes have none."""
    total, weight, provs, n = 0.0, 0.0, [], 0
    for s in segments:
        e = s.get("energy") or {}
        eps = len(s.get("episodes") or [])
        fig = e.get(key) if e.get("available") else None
        if not eps or not fig or fig.get("value") is None:
            continue
        if per_episode:
            total, weight = total + fig["value"], weight + eps
        else:
            dur = float(e.get("duration_s") or s.get("wall_time_s") or 0.0)
            total, weight = total + fig["value"] * dur, weight + dur
        provs.append(fig["provenance"])
        n += eps
    if weight <= 0:
        return None
    return Measured(Estimate(total / weight * scale, None, None, n), _weakest(provs), share=True)


@dataclass
class GroupStats:
    n: int
    expected: int
    success: Estimate
    advancement: Estimate
    duration: Estimate
    sim_duration: Estimate
    steps: Estimate
    energy_kj: Measured
    gpu_w: Measured
    cpu_w: Measured
    total_w: Measured
    terminations: Counter
    videos: int


def _energy_measure(rows, segments, key: str, scale: float, per_episode: bool) -> Measured:
    m = _episode_figure(rows, key, scale)
    if m.estimate.value is None:
        share = _segment_share(segments, key, per_episode, scale)
        if share is not None:
            return share
        seg_notes = [((s.get("energy") or {}).get(key) or {}).get("note") for s in segments
                     if (s.get("energy") or {}).get("available")]
        if any(seg_notes):  # the run was measured, this figure was not: say why
            m.reason = "; ".join(dict.fromkeys(n for n in seg_notes if n))
    return m


def group_stats(rows: Sequence[Mapping[str, Any]], segments: Sequence[Mapping[str, Any]] = (), expected: int | None = None) -> GroupStats:
    """Table II figures of a set of episode rows (segments give run-level energy shares)."""
    n = len(rows)
    return GroupStats(
        n=n,
        expected=n if expected is None else expected,
        success=rate_ci(sum(bool(r["success"]) for r in rows), n),
        advancement=mean_ci([float(r["advancement"]) for r in rows], 0.0, 1.0),
        duration=mean_ci([float(r["wall_time_s"]) for r in rows], 0.0),
        sim_duration=mean_ci([float(r.get("sim_time_s", r["steps"] / 20)) for r in rows], 0.0),
        steps=mean_ci([float(r["steps"]) for r in rows], 0.0),
        energy_kj=_energy_measure(rows, segments, "total_j", 1e-3, True),
        gpu_w=_energy_measure(rows, segments, "gpu_power_w", 1.0, False),
        cpu_w=_energy_measure(rows, segments, "cpu_power_w", 1.0, False),
        total_w=_energy_measure(rows, segments, "total_power_w", 1.0, False),
        terminations=Counter(r["termination"] for r in rows),
        videos=sum(1 for r in rows if r.get("video")),
    )


# -- formatting ------------------------------------------------------------------------------


def _fmt(v: float | None, digits: int) -> str:
    return "n/a" if v is None else f"{v:.{digits}f}"


def fmt_estimate(e: Estimate, digits: int = 1, scale: float = 1.0) -> str:
    if e.value is None:
        return "n/a"
    s = e.scaled(scale)
    if s.low is None or s.high is None:
        return _fmt(s.value, digits)
    return f"{_fmt(s.value, digits)} [{_fmt(s.low, digits)}, {_fmt(s.high, digits)}]"


def fmt_measured(m: Measured, digits: int) -> str:
    if m.estimate.value is None:
        return "n/a"
    text = fmt_estimate(m.estimate, digits)
    if m.approximate:
        text = "~" + text
    text += _PROVENANCE_TAG.get(m.provenance or "", "")
    if m.share:
        text += " (run share)"
    return text


METRICS = ("Episodes", "Success (%)", "Advancement (%)", "Duration (s)", "Episode energy (kJ)",
           "GPU power (W)", "CPU power (W)", "Total power (W)")
POWER_METRICS = ("GPU power (W)", "CPU power (W)", "Total power (W)")


def _cells(st: GroupStats) -> dict[str, str]:
    return {
        "Episodes": str(st.n) if st.n == st.expected else f"{st.n} of {st.expected}",
        "Success (%)": fmt_estimate(st.success, 1, 100.0),
        "Advancement (%)": fmt_estimate(st.advancement, 1, 100.0),
        "Duration (s)": fmt_estimate(st.duration, 1),
        "Episode energy (kJ)": fmt_measured(st.energy_kj, 3),
        "GPU power (W)": fmt_measured(st.gpu_w, 1),
        "CPU power (W)": fmt_measured(st.cpu_w, 1),
        "Total power (W)": fmt_measured(st.total_w, 1),
    }


def _records(label: str, key: str, st: GroupStats, privileged: bool) -> list[dict[str, Any]]:
    def rec(metric, unit, e: Estimate, prov=None, share=False):
        return {"agent": label, "privileged": privileged, "setting": key, "metric": metric, "unit": unit,
                "value": e.value, "ci_low": e.low, "ci_high": e.high, "n": e.n,
                "provenance": prov, "run_share": share or None}

    out = [
        rec("success_rate", "fraction", st.success),
        rec("advancement", "fraction", st.advancement),
        rec("duration_wall", "s", st.duration),
        rec("duration_sim", "s", st.sim_duration),
        rec("steps", "steps", st.steps),
        rec("episode_energy", "kJ", st.energy_kj.estimate, st.energy_kj.provenance, st.energy_kj.share),
        rec("gpu_power", "W", st.gpu_w.estimate, st.gpu_w.provenance, st.gpu_w.share),
        rec("cpu_power", "W", st.cpu_w.estimate, st.cpu_w.provenance, st.cpu_w.share),
        rec("total_power", "W", st.total_w.estimate, st.total_w.provenance, st.total_w.share),
    ]
    for t in TERMINATIONS:
        out.append({"agent": label, "privileged": privileged, "setting": key, "metric": f"termination_{t}",
                    "unit": "episodes", "value": st.terminations.get(t, 0), "n": st.n})
    return out


def _columns(groups: Sequence[Group]) -> list[str]:
    return list(dict.fromkeys(g.label for g in groups))


def _protocols(groups: Sequence[Group]) -> list[dict[str, Any]]:
    unique: dict[str, dict[str, Any]] = {}
    for g in groups:
        unique.setdefault(json.dumps(g.protocol, sort_keys=True), g.protocol)
    return list(unique.values())


def _protocol_title(groups: Sequence[Group]) -> str:
    names = list(dict.fromkeys(str(p.get("name")) for p in _protocols(groups)))
    return f"{' / '.join(names)} protocol" if names else "no results"


def table2(groups: Sequence[Group], paper: bool = False) -> tuple[Table, list[dict[str, Any]]]:
    """Table II (and its CSV records) for ``groups``."""
    agents = _columns(groups)
    columns = agents + ([f"{a} (paper)" for a in PAPER_AGENTS] if paper else [])
    by_key: dict[str, dict[str, Group]] = {}
    for g in groups:
        by_key.setdefault(g.key, {})[g.label] = g
    records: list[dict[str, Any]] = []
    notes: list[str] = []
    blocks: list[tuple[str, list[tuple[str, list[str]]]]] = []

    def paper_cells(key: str, metric: str) -> list[str]:
        if not paper:
            return []
        vals = PAPER_TABLE2.get((key, metric))
        return [f"{v:g}" for v in vals] if vals else ["" for _ in PAPER_AGENTS]

    # All settings: mean power over every episode of each agent.
    all_stats = {}
    for a in agents:
        gs = [g for g in groups if g.label == a]
        all_stats[a] = group_stats([r for g in gs for r in g.episodes], [s for g in gs for s in g.segments])
    blocks.append(("All settings", [
        (m, [_cells(all_stats[a])[m] for a in agents] + paper_cells("all", m)) for m in POWER_METRICS
    ]))
    for key in sorted(by_key, key=_setting_order):
        title = by_key[key][next(iter(by_key[key]))].setting.get("title", key)
        if "-" in key:
            title += f" ({key.partition('-')[2]} start)"
        stats = {}
        for a, g in by_key[key].items():
            stats[a] = group_stats(g.episodes, g.segments, g.expected)
            records += _records(a, key, stats[a], g.privileged)
            h = g.files[0].header
            deviations = []
            protocol_limit = g.protocol.get("no_progress_limit", 750)
            if h.get("env", {}).get("no_progress_limit", protocol_limit) != protocol_limit:
                deviations.append(f"no-progress limit {h['env']['no_progress_limit']} steps "
                                  f"(the protocol's is {protocol_limit})")
            if h.get("env", {}).get("cameras") and h["env"].get("camera_size", 256) != 256:
                deviations.append(f"{h['env']['camera_size']}x{h['env']['camera_size']} cameras (the protocol's are 256)")
            for limit, unit in (("max_steps", "steps"), ("max_seconds", "s")):
                if (h.get("limits") or {}).get(limit) is not None:
                    deviations.append(f"episodes cut at {h['limits'][limit]} {unit} (time_limit)")
            if deviations:
                notes.append(f"{a} on {key}: deviates from the {g.protocol.get('name')} protocol: "
                             + ", ".join(deviations))
            if stats[a].n < g.expected:
                notes.append(f"{a} on {key}: {stats[a].n} of {g.expected} episodes (an unfinished run)")
            if stats[a].videos:
                notes.append(f"{a} on {key}: {stats[a].videos} episode(s) recorded video; their duration and "
                             "energy include rendering and encoding both cameras")
            if stats[a].energy_kj.estimate.value is None:
                notes.append(f"energy of {a} on {key} unavailable: {stats[a].energy_kj.reason}")
            elif stats[a].gpu_w.estimate.value is None:
                notes.append(f"GPU power of {a} on {key} unavailable: {stats[a].gpu_w.reason}")
        rows = []
        for m in METRICS:
            cells = [_cells(stats[a])[m] if a in stats else "" for a in agents]
            rows.append((m, cells + paper_cells(key, m)))
        blocks.append((title, rows))
    legend = [
        *(f"Evaluation {describe_protocol(p)}." for p in _protocols(groups)),
        "Mean [95 % CI] over episodes: Wilson interval for success, Student t for means.",
        "Duration: wall-clock seconds of the agent's reset and all control steps on this machine "
        "(simulated time, steps / 20 Hz, is in the CSV).",
        "Energy and power are gross (idle included, as in the paper), from energy-meter; "
        "(est.) = estimated from CPU utilisation and a TDP model, (int.) = integrated polled power, "
        "no tag = hardware energy counter, ~ = approximate (window short for the source), "
        "(run share) = a concurrent run's energy divided over its episodes.",
    ]
    if any(g.privileged for g in groups):
        legend.append("(privileged): the agent reads true block poses from the simulator; a reference, "
                      "not comparable to agents that see only images and proprioception.")
    if paper:
        legend.append("(paper): the paper's published figures (RTX 4090, its agents), for comparison only.")
    table = Table(f"Table II: power, energy and task performance ({_protocol_title(groups)})", columns, blocks,
                  legend + list(dict.fromkeys(notes)))
    return table, records


def terminations_markdown(groups: Sequence[Group]) -> tuple[str, list[dict[str, Any]]]:
    head = "| Agent | Setting | Episodes | " + " | ".join(t.replace("_", " ") for t in TERMINATIONS) + " |"
    lines = ["**How episodes ended**", "", head, "|---|---|" + "---:|" * (1 + len(TERMINATIONS))]
    recs = []
    for g in groups:
        c = Counter(r["termination"] for r in g.episodes)
        lines.append(f"| {g.label} | {g.key} | {len(g.episodes)} | " + " | ".join(str(c.get(t, 0)) for t in TERMINATIONS) + " |")
        recs.append({"agent": g.label, "setting": g.key, "episodes": len(g.episodes), **{t: c.get(t, 0) for t in TERMINATIONS}})
    return "\n".join(lines) + "\n", recs


# -- training energy (Table I) ---------------------------------------------------------------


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
            raise ResultsFormatError(f"{path}: energy-meter run document without a result (status {doc.get('status')!r})")
    elif fmt == "energy-meter-window":
        window = doc
    else:
        raise ResultsFormatError(f"{path}: expected an energy-meter-run or energy-meter-window document, found format {fmt!r}")
    if doc.get("version") != 1 or window.get("version") != 1:
        raise ResultsFormatError(f"{path}: energy-meter format version {doc.get('version')!r} is not supported (1 is)")
    return {"path": str(path), "status": doc.get("status", "completed"), "window": window}


def _fmt_duration(seconds: float) -> str:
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
    text = f"{fig['value'] * scale:.{digits}f}"
    if fig.get("approximate"):
        text = "~" + text
    return text + _PROVENANCE_TAG.get(fig.get("provenance", ""), "")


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


def training_table(entries: Sequence[tuple[str, Path]], paper: bool = False) -> tuple[Table, list[dict[str, Any]]]:
    """Table I from energy-meter documents, one column per label."""
    docs = [(label, _load_energy_doc(path)) for label, path in entries]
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
        records.append({"agent": label, "metric": "duration", "unit": "s", "value": w["duration_s"], "source": d["path"]})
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


# -- writing ---------------------------------------------------------------------------------


@dataclass
class ReportOutput:
    files: list[Path]
    table2_markdown: str
    plots_note: str | None = None
    sections: list[str] = field(default_factory=list)  # Markdown sections of report.md, plots excluded
    images: list[Path] = field(default_factory=list)


def write_report(results: Sequence[Path | str], out: Path | str, *, training: Sequence[tuple[str, Path]] = (),
                 paper: bool = False, plots: bool = True, title: str = "hanoi-bench report") -> ReportOutput:
    """Write every table (md, tex, csv), the plots and ``report.md`` under ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    groups = load_groups(results)
    files: list[Path] = []

    def put(name: str, text: str) -> None:
        (out / name).write_text(text)
        files.append(out / name)

    t2, t2_records = table2(groups, paper)
    t2_md = to_markdown(t2)
    put("table2.md", t2_md)
    put("table2.tex", to_latex(t2, "tab:hanoi_bench_results"))
    put("table2.csv", write_csv(t2_records))
    term_md, term_records = terminations_markdown(groups)
    put("terminations.md", term_md)
    put("terminations.csv", write_csv(term_records))
    sections = [t2_md, term_md]
    if training:
        t1, t1_records = training_table(training, paper)
        t1_md = to_markdown(t1)
        put("training.md", t1_md)
        put("training.tex", to_latex(t1, "tab:hanoi_bench_training"))
        put("training.csv", write_csv(t1_records))
        sections.append(t1_md)
    plots_note, images = None, []
    if plots:
        from hanoi_env.benchmark.plots import write_plots

        images, plots_note = write_plots(groups, out)
        files += images
    sources = sorted({str(f.path) for g in groups for f in g.files})
    sections.append("Results files: " + ", ".join(f"`{s}`" for s in sources) + "\n")
    page = [f"# {title}", "", *sections]
    if images:
        page.append("**Plots**\n\n" + "\n\n".join(f"![{p.stem}]({p.name})" for p in images) + "\n")
    if plots_note:
        page.append(f"Plots: {plots_note}\n")
    put("report.md", "\n".join(page))
    return ReportOutput(files, t2_md, plots_note, sections, images)
