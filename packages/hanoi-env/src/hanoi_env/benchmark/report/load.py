"""Results files into groups: one agent (and run label), setting and seed set each."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hanoi_env.benchmark.errors import ProtocolMismatchError, ResultsFormatError, UsageError
from hanoi_env.benchmark.results import (
    ResultsFile,
    find_result_paths,
    header_differences,
    protocol_name,
    read_results,
    run_label_of,
    seed_set_of,
)
from hanoi_env.benchmark.run.provenance import PROVENANCE_KEYS, describe_provenance, provenance_digest
from hanoi_env.benchmark.settings import DEFAULT_SEED_SET, SEED_SETS, SETTINGS
from hanoi_env.registration import PAPER_CAP_REFERENCE_MOVES, scaled_step_cap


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


def seed_order(seed_set: str) -> int:
    return list(SEED_SETS).index(seed_set) if seed_set in SEED_SETS else len(SEED_SETS)


def setting_order(key: str) -> tuple[int, str]:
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
                  key=lambda g: (g.privileged, setting_order(g.key), seed_order(g.seed_set), g.label))
