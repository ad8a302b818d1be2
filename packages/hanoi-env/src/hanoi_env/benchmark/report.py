"""Reports from results files: the paper's Table II, terminations, and Table I (training).

``hanoi-bench report RESULTS... --out DIR`` writes, under DIR:

- ``table2.md``, ``table2.tex``, ``table2.csv``: per setting and agent, success rate,
  task advancement, episode duration, episode energy and mean GPU/CPU/total power, each
  with a 95 % interval (:mod:`hanoi_env.benchmark.stats`), plus an "All settings" power
  block as in the paper;
- ``terminations.md``/``.csv``: how episodes ended;
- ``summary.json``: the figures as numbers, per setting and agent (:func:`summary_doc`,
  shaped like ``lerobot-eval``'s ``eval_info.json``; ``docs/formats/summary.md``);
- ``training.md``/``.tex``/``.csv`` (with ``--training``): Table I from energy-meter
  JSON documents (``energy-meter run`` output or a window document);
- ``plans.md``/``.tex``/``.csv``, ``plan_cost.*`` and ``plan_verdicts.jsonl`` (with
  ``--plans``): Tables III and IV of plans files (:mod:`hanoi_env.benchmark.plans`);
- ``report.md``: all of it, with the plots of :mod:`hanoi_env.benchmark.plots`.

Files of the same agent and setting are merged (e.g. shards run on several machines)
when their headers agree; an episode index present twice is an error. All files of one
report must share one evaluation protocol (:mod:`hanoi_env.benchmark.protocols`); Table
II names it in its title and notes.

Rows are kept apart by seed set (``dev``, or the reserved ``test`` seeds: a block titled
"(test seeds)", ``task_group`` ``<key>@test`` in ``summary.json``) and by run label
(``--label``: the column "nsm [full]"). A group whose episodes came from different agent
builds (``--resume --allow-mixed``, or shards run from different code) gets a note naming
which episodes came from which code commit, model digest and configuration.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hanoi_env.benchmark.errors import ProtocolMismatchError, ResultsFormatError, UsageError
from hanoi_env.benchmark.paper import PAPER_AGENTS, PAPER_TABLE2, PAPER_TRAINING
from hanoi_env.benchmark.protocols import describe_protocol
from hanoi_env.benchmark.provenance import PROVENANCE_KEYS, describe_provenance, provenance_digest
from hanoi_env.benchmark.results import (
    ResultsFile,
    find_result_paths,
    header_differences,
    now,
    protocol_name,
    read_results,
    run_label_of,
    seed_set_of,
)
from hanoi_env.benchmark.robustness import robustness_markdown
from hanoi_env.benchmark.runner import TERMINATIONS
from hanoi_env.benchmark.settings import DEFAULT_SEED_SET, SEED_SETS, SETTINGS
from hanoi_env.benchmark.stats import Estimate, mean_ci, rate_ci
from hanoi_env.benchmark.supervision import supervision_markdown
from hanoi_env.benchmark.tables import Table, to_latex, to_markdown, write_csv
from hanoi_env.registration import PAPER_CAP_REFERENCE_MOVES, scaled_step_cap

__all__ = [
    "Group",
    "GroupStats",
    "ReportOutput",
    "check_training",
    "group_stats",
    "load_groups",
    "summary_doc",
    "table2",
    "training_table",
    "write_report",
    "write_summary",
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
    seed_set: str = DEFAULT_SEED_SET
    run_label: str | None = None

    @property
    def task_group(self) -> str:
        """The setting key, ``@test`` added for the test seeds (``summary.json``'s ``task_group``)."""
        return self.key if self.seed_set == DEFAULT_SEED_SET else f"{self.key}@{self.seed_set}"

    def provenance_note(self) -> str | None:
        """Says which episodes came from which agent build, when they came from more than one."""
        known: dict[str, str] = {}
        for f in self.files:
            for doc in (f.header, *[s.get("provenance") or {} for s in f.segments]):
                if any(k in doc for k in PROVENANCE_KEYS):
                    known.setdefault(provenance_digest(doc), describe_provenance(doc))
        by_build: dict[str, list[int]] = {}
        for r in self.episodes:
            digest = r.get("provenance_sha256")
            by_build.setdefault(known.get(digest, f"build {digest}") if digest else "provenance not recorded",
                                []).append(int(r["episode"]))
        if len(by_build) < 2:
            return None
        parts = [f"episodes {_ranges(eps)}: {what}" for what, eps in sorted(by_build.items(), key=lambda x: x[1][0])]
        return f"{self.label} on {self.task_group}: rows of different agent builds (mixed): " + "; ".join(parts)

    @property
    def segments(self) -> list[dict[str, Any]]:
        return [s for f in self.files for s in f.segments]

    @property
    def shards(self) -> list[tuple[int, int]]:
        """The episode ranges of the group's files that are shards (``--episode-range``), sorted."""
        return sorted(f.episode_range for f in self.files if f.header.get("episode_range") is not None)

    def merge_note(self) -> str | None:
        """Says when the group's episodes come from several files or from shards, and which."""
        if len(self.files) < 2 and not self.shards:
            return None
        parts = []
        for f in sorted(self.files, key=lambda f: f.episode_range):
            a, b = f.episode_range
            what = f"episodes {a}-{b - 1}" if f.header.get("episode_range") is not None else "the whole list"
            parts.append(f"{f.path.name} ({what}, {len(f.episodes)} run)")
        if len(self.files) == 1:
            return f"{self.label} on {self.key}: one shard of {self.expected} episodes: {parts[0]}"
        return f"{self.label} on {self.key}: merged from {len(self.files)} results files: " + ", ".join(parts)

    @property
    def protocol(self) -> dict[str, Any]:
        """The evaluation protocol the group's episodes ran under (header ``protocol``)."""
        return self.files[0].header["protocol"]


def _ranges(indices: Sequence[int]) -> str:
    """``0-24, 30`` for sorted episode indices."""
    out: list[str] = []
    for i in sorted(indices):
        if out and (last := out[-1].split("-")[-1]) and int(last) == i - 1:
            out[-1] = f"{out[-1].split('-')[0]}-{i}"
        else:
            out.append(str(i))
    return ", ".join(out)


def display_label(header: Mapping[str, Any]) -> str:
    """A report column: the agent's label, `` [run label]`` when ``--label`` was given."""
    label = run_label_of(header)
    return str(header["agent"]["label"]) + (f" [{label}]" if label else "")


def _seed_order(seed_set: str) -> int:
    return list(SEED_SETS).index(seed_set) if seed_set in SEED_SETS else len(SEED_SETS)


def _setting_order(key: str) -> tuple[int, str]:
    name, _, start = key.partition("-")
    names = list(SETTINGS)
    return (names.index(name) if name in names else len(names), start)


def protocol_cap(protocol: Mapping[str, Any], header: Mapping[str, Any]) -> int | None:
    """The step cap ``protocol`` (a header's) gives the header's setting today: files from before
    the scaled cap (no ``cap_reference_moves``) are judged by today's rule, so a 5-block run
    with the old 7050-step cap shows as a deviation."""
    cap = protocol.get("max_episode_steps")
    n_blocks = (header.get("env") or {}).get("n_blocks") or (header.get("setting") or {}).get("n_blocks")
    if not cap or not n_blocks:
        return cap
    return scaled_step_cap(int(n_blocks), int(cap),
                           int(protocol.get("cap_reference_moves") or PAPER_CAP_REFERENCE_MOVES))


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


def load_groups(paths: Iterable[Path | str], skipped: list[str] | None = None) -> list[Group]:
    """Read results files (and the results files among ``*.jsonl`` in folders) and group them by agent and setting.

    Other ``*.jsonl`` files in folders are skipped; ``skipped``, when given, receives a note on each.
    """
    found, others = find_result_paths(paths)
    if skipped is not None:
        skipped.extend(others)
    if not found:
        extra = f" ({len(others)} other .jsonl file(s) skipped: {others[0]})" if others else ""
        raise UsageError(f"no results files given (pass .jsonl files or folders holding them){extra}")
    files = [read_results(p) for p in found]
    check_one_protocol(files)
    groups: dict[tuple[str, str, str], Group] = {}
    for rf in files:
        path, h = rf.path, rf.header
        k = (display_label(h), h["key"], seed_set_of(h))
        if k not in groups:
            groups[k] = Group(k[0], h["agent"]["name"], bool(h["agent"].get("privileged")), h["key"],
                              h["setting"], h["episodes"], seed_set=k[2], run_label=run_label_of(h))
        g = groups[k]
        where = f"{k[0]} on {g.task_group}"
        if g.files:
            # shards merge; provenance may differ between them (provenance_note says so)
            diffs = header_differences(g.files[0].header, h, ignore=("episode_range",))
            if diffs:
                raise ResultsFormatError(
                    f"{path} and {g.files[0].path} are both {where} but were run differently: " + "; ".join(diffs)
                )
            clash = {r["episode"] for r in g.episodes} & rf.done
            if clash:
                raise ResultsFormatError(
                    f"{path} repeats episode(s) {sorted(clash)[:10]} of {g.files[0].path} ({where})"
                )
        g.files.append(rf)
        g.episodes.extend(rf.episodes)
    for g in groups.values():
        g.episodes.sort(key=lambda r: r["episode"])
    return sorted(groups.values(),
                  key=lambda g: (g.privileged, _setting_order(g.key), _seed_order(g.seed_set), g.label))


# -- statistics ------------------------------------------------------------------------------


@dataclass
class Measured:
    """A mean with its interval and where the numbers came from."""

    estimate: Estimate
    provenance: str | None = None  # weakest provenance of the parts, None when unavailable
    approximate: bool = False
    share: bool = False  # a per-episode share of a concurrent segment's energy
    reason: str | None = None  # why unavailable (or, for a partial figure, why the other episodes lack it)

    @property
    def covers(self) -> int:
        """Episodes the figure is computed over (``estimate.n``)."""
        return self.estimate.n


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
    why = "; ".join(dict.fromkeys(reasons)) or "not measured"
    if not values:
        return Measured(Estimate(None, None, None, 0), reason=why)
    return Measured(mean_ci(values, lower=0.0), _weakest(provs), approx, reason=why if reasons else None)


def _segment_share(rows: Sequence[Mapping[str, Any]], segments: Sequence[Mapping[str, Any]], key: str,
                   per_episode: bool, scale: float) -> Measured | None:
    """Energy per episode (or mean power) of concurrent segments, when episodes have none."""
    total, weight, provs = 0.0, 0.0, []
    wanted = {r["episode"] for r in rows}
    covered: set[int] = set()
    reasons: list[str] = []
    for s in segments:
        e = s.get("energy") or {}
        eps = [i for i in (s.get("episodes") or []) if i in wanted]
        fig = e.get(key) if e.get("available") else None
        if not eps:
            continue
        if not fig or fig.get("value") is None:
            reasons.append((fig or {}).get("note") or e.get("reason") or "not measured")
            continue
        if per_episode:
            total, weight = total + fig["value"], weight + len(eps)
        else:
            dur = float(e.get("duration_s") or s.get("wall_time_s") or 0.0)
            total, weight = total + fig["value"] * dur, weight + dur
        provs.append(fig["provenance"])
        covered.update(eps)
    if weight <= 0:
        return None
    if len(covered) < len(wanted):
        missing = wanted - {i for s in segments for i in (s.get("episodes") or [])}
        if missing:
            reasons.append(f"{len(missing)} episode(s) in no run segment (the run was killed before it ended)")
    why = "; ".join(dict.fromkeys(reasons)) or None
    return Measured(Estimate(total / weight * scale, None, None, len(covered)), _weakest(provs), share=True,
                    reason=why if len(covered) < len(wanted) else None)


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
    concurrency: Counter = field(default_factory=Counter)  # (mode, workers) -> episodes run with >1 worker

    @property
    def concurrent(self) -> int:
        """Episodes that ran while other episodes ran (``--workers`` > 1 or Ray)."""
        return sum(self.concurrency.values())


def episode_concurrency(row: Mapping[str, Any], segments: Sequence[Mapping[str, Any]] = ()) -> dict[str, Any] | None:
    """How an episode ran: its row's ``concurrency``, else its segment's ``mode``/``workers`` (older rows)."""
    c = row.get("concurrency")
    if isinstance(c, dict):
        return c
    for s in segments:
        if row["episode"] in (s.get("episodes") or []):
            return {"mode": s.get("mode"), "workers": s.get("workers")}
    return None


def _concurrency(rows: Sequence[Mapping[str, Any]], segments: Sequence[Mapping[str, Any]]) -> Counter:
    out: Counter = Counter()
    for r in rows:
        c = episode_concurrency(r, segments)
        if c and c.get("mode") not in (None, "serial") and (c.get("workers") is None or c["workers"] > 1):
            out[(str(c["mode"]), c.get("workers"), c.get("cpus"))] += 1
    return out


def _energy_measure(rows, segments, key: str, scale: float, per_episode: bool) -> Measured:
    m = _episode_figure(rows, key, scale)
    if m.estimate.value is None:
        share = _segment_share(rows, segments, key, per_episode, scale)
        if share is not None:
            return share
        seg_notes = [((s.get("energy") or {}).get(key) or {}).get("note") for s in segments
                     if (s.get("energy") or {}).get("available")]
        if any(seg_notes):  # the run was measured, this figure was not: say why
            m.reason = "; ".join(dict.fromkeys(n for n in seg_notes if n))
    return m


def group_stats(rows: Sequence[Mapping[str, Any]], segments: Sequence[Mapping[str, Any]] = (),
                expected: int | None = None) -> GroupStats:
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
        concurrency=_concurrency(rows, segments),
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


def fmt_measured(m: Measured, digits: int, of: int | None = None) -> str:
    """``m`` as a cell; ``of`` (the row's episodes) adds "(k of n)" when the figure covers fewer."""
    if m.estimate.value is None:
        return "n/a"
    text = fmt_estimate(m.estimate, digits)
    if m.approximate:
        text = "~" + text
    text += _PROVENANCE_TAG.get(m.provenance or "", "")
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


def concurrency_note(who: str, st: GroupStats) -> str | None:
    """Says which durations were measured with concurrent workers and how their energy is attributed."""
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
    return (f"{who}: {st.concurrent} of {st.n} episodes ran concurrently ({', '.join(how)}): their durations "
            "include waiting for shared CPU cores and are not comparable with serial ones; " + energy)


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
    agents = _columns(groups)
    columns = agents + ([f"{a} (paper)" for a in PAPER_AGENTS] if paper else [])
    by_key: dict[tuple[str, str], dict[str, Group]] = {}
    for g in groups:
        by_key.setdefault((g.key, g.seed_set), {})[g.label] = g
    records: list[dict[str, Any]] = []
    notes: list[str] = []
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
    for key, seed_set in sorted(by_key, key=lambda k: (_setting_order(k[0]), _seed_order(k[1]))):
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
                notes.append(f"{a} on {key_named}: deviates from the {g.protocol.get('name')} protocol: "
                             + ", ".join(deviations))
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
                notes.append(f"energy of {a} on {key_named} unavailable: {stats[a].energy_kj.reason}")
            elif stats[a].gpu_w.estimate.value is None:
                notes.append(f"GPU power of {a} on {key_named} unavailable: {stats[a].gpu_w.reason}")
            notes += coverage_notes(f"{a} on {key_named}", stats[a])
            if (note := concurrency_note(f"{a} on {key_named}", stats[a])) is not None:
                notes.append(note)
        rows = []
        for m in METRICS:
            cells = [_cells(stats[a])[m] if a in stats else "" for a in agents]
            rows.append((m, cells + paper_cells(key, m)))
        blocks.append((title, rows))
    seed_sets = list(dict.fromkeys(g.seed_set for g in groups))
    legend = [
        *(f"Evaluation {describe_protocol(p)}." for p in _protocols(groups)),
        _seed_legend(seed_sets),
        "Mean [95 % CI] over episodes: Wilson interval for success, Student t for means.",
        "Duration: wall-clock seconds of the agent's reset and all control steps on this machine "
        "(simulated time, steps / 20 Hz, is in the CSV).",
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
                  legend + list(dict.fromkeys(notes)))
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


# -- summary.json ----------------------------------------------------------------------------

SUMMARY_FORMAT = "hanoi-bench-summary"
SUMMARY_VERSION = 1


def _est(e: Estimate, scale: float = 1.0) -> dict[str, Any]:
    s = e.scaled(scale)
    return {"value": s.value, "ci_low": s.low, "ci_high": s.high, "n": s.n}


def _measured(m: Measured, of: int) -> dict[str, Any]:
    return {**_est(m.estimate), "covers": m.covers, "of": of, "provenance": m.provenance,
            "approximate": m.approximate, "run_share": m.share, "reason": m.reason}


def _eval_s(groups: Sequence[Group]) -> float:
    """Wall seconds of the groups' run segments (else of their episodes)."""
    segs = [s for g in groups for s in g.segments]
    if segs:
        return round(sum(float(s.get("wall_time_s") or 0.0) for s in segs), 3)
    return round(sum(float(r["wall_time_s"]) for g in groups for r in g.episodes), 3)


def _aggregate(groups: Sequence[Group]) -> dict[str, Any]:
    rows = [r for g in groups for r in g.episodes]
    n, eval_s = len(rows), _eval_s(groups)
    return {"n_episodes": n, "pc_success": 100.0 * sum(bool(r["success"]) for r in rows) / n if n else None,
            "eval_s": eval_s, "eval_ep_s": eval_s / n if n else None,
            "video_paths": [r["video"] for r in rows if r.get("video")]}


def summary_doc(groups: Sequence[Group]) -> dict[str, Any]:
    """``summary.json``: per setting and agent, the Table II figures as numbers (docs/formats/summary.md).

    Shaped like ``lerobot-eval``'s ``eval_info.json``: ``per_task`` (one entry per agent and
    setting, ``task_group`` = the setting key, ``metrics`` with ``pc_success``,
    ``n_episodes``, ``eval_s``, ``eval_ep_s``, ``video_paths`` and hanoi-bench's own
    figures; ``seed_set``, ``run_label``), ``per_group`` (task group -> agent label -> the
    same metrics; the task group is the setting key, ``<key>@test`` on the test seeds), ``per_agent``
    (label -> every setting together) and ``overall`` (the single agent's, null with several).
    """
    from hanoi_env import __version__

    per_task, per_group = [], {}
    for g in groups:
        st = group_stats(g.episodes, g.segments, g.expected)
        metrics = {
            **_aggregate([g]),
            "expected_episodes": g.expected,
            "success_rate": _est(st.success),
            "avg_advancement": _est(st.advancement),
            "duration_s": {**_est(st.duration), "concurrent_episodes": st.concurrent},
            "sim_duration_s": _est(st.sim_duration),
            "steps": _est(st.steps),
            "energy_kj": _measured(st.energy_kj, st.n),
            "gpu_power_w": _measured(st.gpu_w, st.n),
            "cpu_power_w": _measured(st.cpu_w, st.n),
            "total_power_w": _measured(st.total_w, st.n),
            "terminations": {t: st.terminations.get(t, 0) for t in TERMINATIONS},
        }
        per_task.append({"task_group": g.task_group, "agent": g.label, "agent_name": g.agent,
                         "run_label": g.run_label, "privileged": g.privileged, "setting": g.setting,
                         "seed_set": g.seed_set, "results_files": [str(f.path) for f in g.files],
                         "provenance_note": g.provenance_note(), "metrics": metrics})
        per_group.setdefault(g.task_group, {})[g.label] = metrics
    agents = _columns(groups)
    per_agent = {a: _aggregate([g for g in groups if g.label == a]) for a in agents}
    protocols = _protocols(groups)
    return {"format": SUMMARY_FORMAT, "version": SUMMARY_VERSION, "hanoi_env_version": __version__,
            "created_at": now(), "protocol": protocols[0] if protocols else None,
            "per_task": per_task, "per_group": per_group, "per_agent": per_agent,
            "overall": per_agent[agents[0]] if len(agents) == 1 else None}


def write_summary(groups: Sequence[Group], path: Path | str) -> Path:
    """Write :func:`summary_doc` of ``groups`` to ``path`` (JSON, no NaN)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summary_doc(groups), indent=1, allow_nan=False) + "\n")
    return path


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


def check_training(entries: Sequence[tuple[str, Path]]) -> None:
    """Raise :class:`ResultsFormatError` for a ``--training`` file that Table I could not read."""
    for _, path in entries:
        _load_energy_doc(Path(path))


_PROVENANCE_ORDER = ("unavailable", "estimated", "integrated", "counter")  # weakest first


def _sum_figures(figs: Sequence[Mapping[str, Any] | None]) -> dict[str, Any] | None:
    """One figure for the sum of ``figs`` (None unless every one has a value); its provenance
    is the weakest of theirs (an estimate plus a counter reading is an estimate)."""
    if not figs or any(not f or f.get("value") is None for f in figs):
        return next((dict(f) for f in figs if f and f.get("value") is None), None)
    provenance = min((f.get("provenance", "unavailable") for f in figs),
                     key=lambda p: _PROVENANCE_ORDER.index(p) if p in _PROVENANCE_ORDER else 0)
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


# -- writing ---------------------------------------------------------------------------------


@dataclass
class ReportOutput:
    files: list[Path]
    table2_markdown: str
    plots_note: str | None = None
    sections: list[str] = field(default_factory=list)  # Markdown sections of report.md, plots excluded
    images: list[Path] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)  # *.jsonl files in the folders given that are not results


def write_report(results: Sequence[Path | str], out: Path | str, *, training: Sequence[tuple[str, Path]] = (),
                 paper: bool = False, plots: bool = True, title: str = "hanoi-bench report",
                 plans: Sequence[Path | str] = (), parse: str = "strict") -> ReportOutput:
    """Write every table (md, tex, csv), the plots and ``report.md`` under ``out``."""
    from hanoi_env.benchmark.plans import load_plans

    out = Path(out)
    plan_records = load_plans(plans) if plans else []  # a malformed plans file fails before anything is written
    out.mkdir(parents=True, exist_ok=True)
    skipped: list[str] = []
    groups = load_groups(results, skipped)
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
    files.append(write_summary(groups, out / "summary.json"))
    sections = [t2_md, term_md]
    rob_md, rob_records = robustness_markdown(groups)
    if rob_md:
        put("robustness.md", rob_md)
        put("robustness.csv", write_csv(rob_records))
        sections.append(rob_md)
    sup_md, sup_records = supervision_markdown(groups)
    if sup_md:
        put("supervision.md", sup_md)
        put("supervision.csv", write_csv(sup_records))
        sections.append(sup_md)
    if training:
        t1, t1_records = training_table(training, paper)
        t1_md = to_markdown(t1)
        put("training.md", t1_md)
        put("training.tex", to_latex(t1, "tab:hanoi_bench_training"))
        put("training.csv", write_csv(t1_records))
        sections.append(t1_md)
    if plan_records:
        from hanoi_env.benchmark.plans import plan_tables, write_plan_tables

        verdicts, t3, t4 = plan_tables(plan_records, parse, paper)
        files += write_plan_tables(out, verdicts, t3, t4)
        sections += [to_markdown(t3[0])] + ([to_markdown(t4[0])] if t4 is not None else [])
        sections.append("Plans files: " + ", ".join(f"`{p}`" for p in plans) + f" (read {parse})\n")
    plots_note, images = None, []
    if plots:
        from hanoi_env.benchmark.plots import write_plots

        images, plots_note = write_plots(groups, out)
        files += images
    sources = sorted({str(f.path) for g in groups for f in g.files})
    sections.append("Results files: " + ", ".join(f"`{s}`" for s in sources) + "\n")
    if skipped:
        sections.append("Skipped (not results files): " + "; ".join(f"`{s.split(': ', 1)[0]}`" for s in skipped)
                        + "\n")
    page = [f"# {title}", "", *sections]
    if images:
        page.append("**Plots**\n\n" + "\n\n".join(f"![{p.stem}]({p.name})" for p in images) + "\n")
    if plots_note:
        page.append(f"Plots: {plots_note}\n")
    put("report.md", "\n".join(page))
    return ReportOutput(files, t2_md, plots_note, sections, images, skipped)
