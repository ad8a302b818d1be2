"""Table II (success, advancement, duration, energy, power per setting and agent) and terminations."""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Sequence
from typing import Any

from hanoi_env.benchmark.protocols import describe_protocol
from hanoi_env.benchmark.report.aggregate import PROVENANCE_TAG, GroupStats, Measured, group_stats
from hanoi_env.benchmark.report.load import Group, protocol_cap, seed_order, setting_order
from hanoi_env.benchmark.report.paper import PAPER_AGENTS, PAPER_TABLE2
from hanoi_env.benchmark.report.stats import Estimate
from hanoi_env.benchmark.report.tables import Table
from hanoi_env.benchmark.run.runner import TERMINATIONS
from hanoi_env.benchmark.settings import DEFAULT_SEED_SET, SEED_SETS
from hanoi_env.spec import CONTROL_FREQ


def _fmt(v: float | None, digits: int) -> str:
    return "n/a" if v is None else f"{v:.{digits}f}"


def fmt_estimate(e: Estimate, digits: int = 1, scale: float = 1.0) -> str:
    if e.value is None:
        return "n/a"
    s = e.scaled(scale)
    if s.low is None or s.high is None:
        return _fmt(s.value, digits)
    return f"{_fmt(s.value, digits)} [{_fmt(s.low, digits)}, {_fmt(s.high, digits)}]"


def fmt_measured(m: Measured, digits: int, of: int | None = None) -> str:
    """``m`` as a cell; ``of`` (the row's episodes) adds "(k of n)" when the figure covers fewer."""
    if m.estimate.value is None:
        return "n/a"
    text = fmt_estimate(m.estimate, digits)
    if m.approximate:
        text = "~" + text
    text += PROVENANCE_TAG.get(m.provenance or "", "")
    if m.share:
        text += " (run share)"
    if of is not None and m.covers < of:
        text += f" ({m.covers} of {of})"
    return text


def _concurrency_tag(st: GroupStats) -> str:
    if not st.concurrent:
        return ""
    if st.concurrent < st.n:
        return f" ({st.concurrent} of {st.n} concurrent)"
    workers = {w for _, w, _ in st.concurrency}
    return f" ({workers.pop()} workers)" if len(workers) == 1 and None not in workers else " (concurrent)"


METRICS = ("Episodes", "Success (%)", "Advancement (%)", "Duration (s)", "Episode energy (kJ)",
           "GPU power (W)", "CPU power (W)", "Total power (W)")
POWER_METRICS = ("GPU power (W)", "CPU power (W)", "Total power (W)")
_ENERGY_FIELDS = (("Episode energy (kJ)", "energy_kj", 3), ("GPU power (W)", "gpu_w", 1),
                  ("CPU power (W)", "cpu_w", 1), ("Total power (W)", "total_w", 1))


def _cells(st: GroupStats) -> dict[str, str]:
    cells = {
        "Episodes": str(st.n) if st.n == st.expected else f"{st.n} of {st.expected}",
        "Success (%)": fmt_estimate(st.success, 1, 100.0),
        "Advancement (%)": fmt_estimate(st.advancement, 1, 100.0),
        "Duration (s)": fmt_estimate(st.duration, 1) + (_concurrency_tag(st) if st.n else ""),
    }
    for metric, attr, digits in _ENERGY_FIELDS:
        cells[metric] = fmt_measured(getattr(st, attr), digits, st.n)
    return cells


def coverage_notes(who: str, st: GroupStats, metrics: Sequence[str] = METRICS) -> list[str]:
    """One note per reason for the energy/power figures of ``st`` that cover fewer episodes than the row."""
    partial: dict[tuple[int, str], list[str]] = {}
    for metric, attr, _ in _ENERGY_FIELDS:
        m: Measured = getattr(st, attr)
        if metric in metrics and m.estimate.value is not None and m.covers < st.n:
            partial.setdefault((m.covers, m.reason or "not measured"), []).append(metric.split(" (")[0])
    out = []
    for (k, why), names in partial.items():
        what = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
        out.append(f"{what} of {who} cover {k} of {st.n} episodes (the other {st.n - k}: {why})")
    return out


def concurrency_note(st: GroupStats) -> tuple[str, str] | None:
    """``(detail, rule)`` for a group with durations measured beside concurrent workers: which
    episodes and how (the cell's), and what that means for duration and energy (shared)."""
    if not st.concurrent:
        return None
    how = []
    for (mode, workers, cpus), k in sorted(st.concurrency.items(), key=lambda x: str(x[0])):
        where = (f"{workers} worker processes" + (f" on {cpus} CPUs" if cpus else "")) if mode == "processes" \
            else f"{workers or 'several'} Ray actors"
        how.append(f"{k} with {where}")
    if st.energy_kj.share:
        energy = ("per-episode energy cannot be separated then, so episode energy is each run segment's "
                  "measured energy divided over its episodes and power the segment's mean (run share)")
    elif st.energy_kj.estimate.value is not None:
        energy = ("per-episode energy cannot be separated then, so those episodes carry none and the energy "
                  "and power figures cover the others only")
    else:
        energy = "per-episode energy cannot be separated then"
    return (f"{st.concurrent} of {st.n} episodes: {', '.join(how)}",
            "Ran concurrently: durations include waiting for shared CPU cores and are not comparable with "
            "serial ones; " + energy)


class CellNotes:
    """Notes that hold for several cells, each said once with the cells it names (by agent)."""

    def __init__(self) -> None:
        self._cells: dict[str, dict[str, list[str]]] = {}  # note -> agent -> cells

    def add(self, note: str, agent: str, cell: str) -> None:
        self._cells.setdefault(note, {}).setdefault(agent, []).append(cell)

    def lines(self) -> list[str]:
        return [f"{note}: " + "; ".join(f"{a} on {', '.join(cells)}" for a, cells in by.items())
                for note, by in self._cells.items()]


def _records(label: str, key: str, st: GroupStats, privileged: bool,
             seed_set: str = DEFAULT_SEED_SET) -> list[dict[str, Any]]:
    def rec(metric, unit, e: Estimate, prov=None, share=False):
        return {"agent": label, "privileged": privileged, "setting": key, "seed_set": seed_set,
                "metric": metric, "unit": unit,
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
        out.append({"agent": label, "privileged": privileged, "setting": key, "seed_set": seed_set,
                    "metric": f"termination_{t}",
                    "unit": "episodes", "value": st.terminations.get(t, 0), "n": st.n})
    return out


def agent_columns(groups: Sequence[Group]) -> list[str]:
    return list(dict.fromkeys(g.label for g in groups))


def run_protocols(groups: Sequence[Group]) -> list[dict[str, Any]]:
    unique: dict[str, dict[str, Any]] = {}
    for g in groups:
        unique.setdefault(json.dumps(g.protocol, sort_keys=True), g.protocol)
    return list(unique.values())


def _protocol_title(groups: Sequence[Group]) -> str:
    names = list(dict.fromkeys(str(p.get("name")) for p in run_protocols(groups)))
    return f"{' / '.join(names)} protocol" if names else "no results"


def _across_settings(groups: Sequence[Group]) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Every episode row and run segment of ``groups``, episodes numbered ``(setting key, episode)``:
    each setting numbers its episodes from 0, and a segment's energy share must cover its own
    setting's episodes only."""
    rows = [{**r, "episode": (g.key, r["episode"])} for g in groups for r in g.episodes]
    segments = [{**s, "episodes": [(g.key, i) for i in (s.get("episodes") or [])]}
                for g in groups for s in g.segments]
    return rows, segments


def _seed_legend(seed_sets: Sequence[str]) -> str:
    dev = f"dev seeds (the development seeds, episode i: reset seed base+i, below {SEED_SETS['test']:,})"
    test = (f"test seeds (the reserved block nobody tunes on, episode i: reset seed "
            f"{SEED_SETS['test']:,}+base+i)")
    if list(seed_sets) == [DEFAULT_SEED_SET]:
        return f"Seeds: every row is on the {dev}."
    if DEFAULT_SEED_SET not in seed_sets:
        return f"Seeds: every row is on the {test}."
    return f"Seeds: rows titled (test seeds) are on the {test}; the others on the {dev}."


def table2(groups: Sequence[Group], paper: bool = False) -> tuple[Table, list[dict[str, Any]]]:
    """Table II (and its CSV records) for ``groups``."""
    agents = agent_columns(groups)
    columns = agents + ([f"{a} (paper)" for a in PAPER_AGENTS] if paper else [])
    by_key: dict[tuple[str, str], dict[str, Group]] = {}
    for g in groups:
        by_key.setdefault((g.key, g.seed_set), {})[g.label] = g
    records: list[dict[str, Any]] = []
    notes: list[str] = []
    shared = CellNotes()
    blocks: list[tuple[str, list[tuple[str, list[str]]]]] = []

    def paper_cells(key: str, metric: str) -> list[str]:
        if not paper:
            return []
        vals = PAPER_TABLE2.get((key, metric))
        return [f"{v:g}" for v in vals] if vals else ["" for _ in PAPER_AGENTS]

    any_concurrent = False
    # All settings: mean power over every episode of each agent.
    all_stats = {}
    for a in agents:
        gs = [g for g in groups if g.label == a]
        rows, segments = _across_settings(gs)
        all_stats[a] = group_stats(rows, segments)
        notes += coverage_notes(f"{a} (all settings)", all_stats[a], POWER_METRICS)
    blocks.append(("All settings", [
        (m, [_cells(all_stats[a])[m] for a in agents] + paper_cells("all", m)) for m in POWER_METRICS
    ]))
    for key, seed_set in sorted(by_key, key=lambda k: (setting_order(k[0]), seed_order(k[1]))):
        block = by_key[(key, seed_set)]
        title = block[next(iter(block))].setting.get("title", key)
        extra = [f"{key.partition('-')[2]} start"] if "-" in key else []
        if seed_set != DEFAULT_SEED_SET:
            extra.append(f"{seed_set} seeds")
        if extra:
            title += f" ({', '.join(extra)})"
        stats = {}
        for a, g in block.items():
            stats[a] = group_stats(g.episodes, g.segments, g.expected)
            any_concurrent = any_concurrent or bool(stats[a].concurrent)
            records += _records(a, key, stats[a], g.privileged, seed_set)
            key_named = g.task_group
            h = g.files[0].header
            deviations = []
            protocol_limit = g.protocol.get("no_progress_limit", 750)
            if h.get("env", {}).get("no_progress_limit", protocol_limit) != protocol_limit:
                deviations.append(f"no-progress limit {h['env']['no_progress_limit']} steps "
                                  f"(the protocol's is {protocol_limit})")
            cap, expected = h.get("env", {}).get("max_episode_steps"), protocol_cap(g.protocol, h)
            if cap != expected:
                deviations.append(f"step cap {cap if cap else 'none'} (the protocol's for this setting is "
                                  f"{expected if expected else 'none'})")
            if h.get("env", {}).get("cameras") and h["env"].get("camera_size", 256) != 256:
                deviations.append(f"{h['env']['camera_size']}x{h['env']['camera_size']} cameras "
                                  "(the protocol's are 256)")
            for limit, unit in (("max_steps", "steps"), ("max_seconds", "s")):
                if (h.get("limits") or {}).get(limit) is not None:
                    deviations.append(f"episodes cut at {h['limits'][limit]} {unit} (time_limit)")
            if deviations:
                shared.add(f"Deviates from the {g.protocol.get('name')} protocol ({', '.join(deviations)})", a,
                           key_named)
            if (merged := g.merge_note()) is not None:
                notes.append(merged)
            if (mixed := g.provenance_note()) is not None:
                notes.append(mixed)
            if stats[a].n < g.expected:
                why = "shards missing or unfinished" if g.shards else "an unfinished run"
                notes.append(f"{a} on {key_named}: {stats[a].n} of {g.expected} episodes ({why})")
            if stats[a].videos:
                notes.append(f"{a} on {key_named}: {stats[a].videos} episode(s) recorded video; their duration and "
                             "energy include rendering and encoding both cameras")
            if stats[a].energy_kj.estimate.value is None:
                shared.add(f"Energy unavailable ({stats[a].energy_kj.reason})", a, key_named)
            elif stats[a].gpu_w.estimate.value is None:
                shared.add(f"GPU power unavailable ({stats[a].gpu_w.reason})", a, key_named)
            notes += coverage_notes(f"{a} on {key_named}", stats[a])
            if (concurrent := concurrency_note(stats[a])) is not None:
                shared.add(concurrent[1], a, f"{key_named} ({concurrent[0]})")
        rows = []
        for m in METRICS:
            cells = [_cells(stats[a])[m] if a in stats else "" for a in agents]
            rows.append((m, cells + paper_cells(key, m)))
        blocks.append((title, rows))
    seed_sets = list(dict.fromkeys(g.seed_set for g in groups))
    legend = [
        *(f"Evaluation {describe_protocol(p)}." for p in run_protocols(groups)),
        _seed_legend(seed_sets),
        "Mean [95 % CI] over episodes: Wilson interval for success, Student t for means.",
        "Duration: wall-clock seconds of the agent's reset and all control steps on this machine "
        f"(simulated time, steps / {CONTROL_FREQ} Hz, is in the CSV).",
        "Energy and power are gross (idle included, as in the paper), from energy-meter; "
        "(est.) = estimated from CPU utilisation and a TDP model, (int.) = integrated polled power, "
        "no tag = hardware energy counter, ~ = approximate (window short for the source), "
        "(run share) = a concurrent run's energy divided over its episodes.",
    ]
    if any(" episodes (the other " in n for n in notes):
        legend.append("(k of n) after an energy or power figure: it covers k of the row's n episodes "
                      "(the notes say why).")
    if any_concurrent:
        legend.append("Duration (N workers) / (k of n concurrent): measured while N episodes ran at once "
                      "(--workers or --ray), so not comparable with serial durations (the notes say more).")
    if any(g.privileged for g in groups):
        legend.append("(privileged): the agent reads true block poses from the simulator; a reference, "
                      "not comparable to agents that see only images and proprioception.")
    if paper:
        legend.append("(paper): the paper's published figures (RTX 4090, its agents), for comparison only.")
    table = Table(f"Table II: power, energy and task performance ({_protocol_title(groups)})", columns, blocks,
                  legend + list(dict.fromkeys(notes)) + shared.lines())
    return table, records


def terminations_markdown(groups: Sequence[Group]) -> tuple[str, list[dict[str, Any]]]:
    head = "| Agent | Setting | Seeds | Episodes | " + " | ".join(t.replace("_", " ") for t in TERMINATIONS) + " |"
    lines = ["**How episodes ended**", "", head, "|---|---|---|" + "---:|" * (1 + len(TERMINATIONS))]
    recs = []
    for g in groups:
        c = Counter(r["termination"] for r in g.episodes)
        lines.append(f"| {g.label} | {g.key} | {g.seed_set} | {len(g.episodes)} | "
                     + " | ".join(str(c.get(t, 0)) for t in TERMINATIONS) + " |")
        recs.append({"agent": g.label, "setting": g.key, "seed_set": g.seed_set, "episodes": len(g.episodes),
                     **{t: c.get(t, 0) for t in TERMINATIONS}})
    return "\n".join(lines) + "\n", recs
