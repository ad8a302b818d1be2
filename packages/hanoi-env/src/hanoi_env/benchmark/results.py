"""Results files: JSON Lines, one file per agent and setting, streamed and resumable.

Format ``hanoi-bench-results``, version 2. Each line is one JSON object with a ``type``.
Line 1 is the header; then one ``episode`` line per finished episode, written (and
fsync'ed) as the episode ends, in completion order; then one ``segment`` line per
invocation that ran episodes (a resumed file has several). A reader sorts episodes by
``episode``. A last line without its newline (the writer was killed mid-line) is
dropped by readers and removed by ``--resume``. No value is NaN or infinite.

Versions: 2 added the evaluation protocol (header ``protocol``), which changes what a row
means (whether an illegal move ends the episode, the step cap, which blocks are used).
Readers accept version 2 only: a version-1 file (all written before the protocols, with
``strict`` semantics) raises :class:`~hanoi_env.benchmark.errors.ResultsVersionError`
saying to re-run its episodes; it is never mixed with newer rows.

## header

| key | meaning |
|---|---|
| ``type``, ``format``, ``version`` | ``"header"``, ``"hanoi-bench-results"``, ``2`` |
| ``hanoi_env_version`` | version of hanoi-env that wrote the file |
| ``created_at`` | UTC, ISO 8601 |
| ``agent`` | ``name``, ``target`` (``module:attr``), ``options`` (keyword arguments, dotted keys as given), ``distribution`` (``"pkg version"`` or null), ``label`` (report name, "(privileged)" included), ``privileged``, ``cameras``, ``planner_guided`` |
| ``run_label`` | ``--label`` (a configuration of the agent, e.g. an ablation) or null; in the file name and the report column (``nsm [full]``) |
| ``agent_code`` | the agent's package: ``package``, ``path``, ``commit`` (HEAD), ``tree`` (git tree of the package folder), ``dirty``, ``diff_sha256``; git fields null outside a checkout (:mod:`hanoi_env.benchmark.run.provenance`) |
| ``agent_config``, ``model_digest`` | the built agent's attributes of those names (its effective configuration, a digest of its model files), or null |
| ``setting`` | ``name`` (``move``/``hanoi3``/``hanoi4``/``hanoi5``), ``n_blocks``, ``task``, ``title``, ``start`` (``tower``/``random``) |
| ``key`` | ``name`` for tower starts, ``name-random`` otherwise |
| ``protocol`` | the evaluation protocol (:mod:`hanoi_env.benchmark.protocols`): ``name`` (``paper``/``strict``), ``illegal_move`` (``allow``/``fail``), ``max_episode_steps`` (7050 or null), ``no_progress_limit`` (750), ``block_pool`` (``[1, 2, 3, 4]``: 3-block settings draw 3 per episode seed; null: blocks 1..n), ``cap_reference_moves`` (15: the cap scales beyond 15 optimal moves; absent in files before it) |
| ``env`` | the env's arguments: ``n_blocks``, ``task``, ``obs_mode``, ``cameras``, ``camera_size``, ``no_progress_limit``, ``illegal_move``, and the harness's ``max_episode_steps`` cap (the protocol's for this setting: 7050 up to 4 blocks, 14,570 for 5) |
| ``limits`` | ``max_steps``, ``max_seconds`` (null: none) |
| ``seed_set`` | ``dev`` (the development seeds) or ``test`` (the reserved block: seeds 1,000,000 + base + i); absent in older files: ``dev`` |
| ``base_seed``, ``episodes``, ``seeds`` | N and the reset seed of each episode index |
| ``specs_sha256`` | digest of every episode's seed, initial and goal configuration |
| ``episode_range`` | only in a shard (``--episode-range A:B``): ``[A, B]``, the file holds episodes A..B-1 of the N |
| ``host``, ``python`` | where the file was created |

``--resume`` requires every key except ``created_at``, ``host``, ``python``,
``agent.distribution`` and ``agent.label`` to match (a mismatch names the differing
keys, nested ones dotted: ``env.no_progress_limit``); a file of another protocol is
refused with :class:`~hanoi_env.benchmark.errors.ProtocolMismatchError` naming both.
The provenance keys (``agent_code``, ``agent_config``, ``model_digest``) are compared by
identity (the package's committed git tree, not HEAD itself nor uncommitted changes,
which are recorded only) and a difference
raises :class:`~hanoi_env.benchmark.errors.ProvenanceMismatchError` unless
``--allow-mixed``; a file that records no provenance (written before it) is resumed.
One exception: a larger ``--episodes`` with the same seed and options extends the run
(the first N episodes are the same): the header is rewritten with the new ``episodes``,
``seeds`` and ``specs_sha256`` and the next segment records ``extended_from``. Shards of
one run (same header but ``episode_range``) are merged by reports.

## episode

| key | meaning |
|---|---|
| ``episode``, ``seed`` | index (0..N-1) and reset seed |
| ``initial``, ``goal`` | configurations, area -> block ids bottom to top (the episode's blocks: under ``paper``, 3 of 1-4 in the 3-block settings) |
| ``start`` | ``sha256`` (16 hex digits of the rounded physics state after reset) and ``block_pos`` (block id -> x, y, z): equal for every agent on the same spec |
| ``optimal_moves`` | optimal plan length; ``subtasks_total`` = 2 x that |
| ``success`` | goal reached (detector) |
| ``subtasks_completed``, ``subtasks_total``, ``advancement`` | detector's high-water mark, total, their ratio |
| ``termination`` | ``success``, ``illegal_move`` (``strict`` protocol only), ``no_progress`` (750 steps without a sub-task), ``time_limit`` (the protocol's cap, ``paper``: 7050 steps up to 4 blocks, scaled beyond, or ``--max-steps``/``--max-seconds``), ``agent_error`` |
| ``violation`` | the detector's illegal-move message (under ``paper`` the episode went on; under ``strict`` it ended there), or null |
| ``error`` | ``{"message", "traceback"}`` for ``agent_error``, else null |
| ``steps``, ``sim_time_s`` | control steps and steps / 20 Hz |
| ``wall_time_s`` | wall-clock duration: agent reset + all steps (env reset excluded) |
| ``agent_time_s`` | time spent inside the agent's ``act`` |
| ``final_state`` | the detector's last settled configuration |
| ``commands`` | planner-guided agents only: the commands given, in order |
| ``agent_record`` | agents with ``episode_record()`` only: what the agent reports about its episode (the NSM agent: its plans, with the step and reason of each replan, and recovery events); an ``events`` list of ``{"event": KIND, ...}`` feeds ``report``'s supervision table |
| ``energy`` | see :mod:`hanoi_env.benchmark.run.energy`; ``{"available": false, "reason"}`` when not measured per episode (energy-meter missing, or episodes ran concurrently) |
| ``video`` | path of the MP4, or null |
| ``worker`` | ``host:pid`` that ran it; ``finished_at``: UTC time |
| ``provenance_sha256`` | digest of the agent build that ran it (:func:`~hanoi_env.benchmark.run.provenance.provenance_digest` of its ``agent_code``, ``agent_config``, ``model_digest``); absent in older rows |
| ``concurrency`` | how it ran: ``mode`` (``serial``, ``processes``, ``ray``), ``workers`` (episodes at once), ``cpus`` (CPUs of the machine, null on Ray). Durations of episodes with ``workers`` > 1 include waiting for shared cores; reports flag them. Optional: rows written before it are read through their segment's ``mode``/``workers`` |

## segment

``started_at``, ``ended_at``, ``status`` (``completed``, ``interrupted``, ``failed``),
``mode`` (``serial``, ``processes``, ``ray``), ``workers``, ``episodes`` (indices run in
this invocation), ``wall_time_s``, ``idle`` (energy-meter idle baseline or null),
``energy`` (the energy object of the whole segment, all concurrent episodes together;
reports share it over the segment's episodes when per-episode energy is unavailable),
``power_trace`` (device -> ``{"t", "power_w"}``, seconds from the segment start) and,
after ``--resume`` with a larger ``--episodes``, ``extended_from`` (the episode count before),
and ``provenance`` (the invocation's ``agent_code``, ``agent_config``, ``model_digest`` and
their ``sha256``; absent in older segments).

Every key added since version 2 first appeared is optional, so every version-2 file still
reads (``seed_set``, ``run_label`` and the provenance keys among them).

The same schema, with examples: ``docs/formats/results.md``.
"""  # noqa: E501

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import socket
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TextIO

from hanoi_env.benchmark.errors import (
    ProtocolMismatchError,
    ProvenanceMismatchError,
    ResultsExistError,
    ResultsFormatError,
    ResultsVersionError,
    ResumeMismatchError,
)
from hanoi_env.benchmark.run.provenance import PROVENANCE_KEYS, provenance_differences
from hanoi_env.benchmark.settings import DEFAULT_SEED_SET, EpisodeSpec

__all__ = [
    "FORMAT",
    "VERSION",
    "ResultsFile",
    "ResultsWriter",
    "check_results_file",
    "find_result_paths",
    "header_differences",
    "make_header",
    "protocol_name",
    "read_results",
    "run_label_of",
    "seed_set_of",
    "specs_digest",
]

FORMAT = "hanoi-bench-results"
VERSION = 2  # 2: the evaluation protocol (header ``protocol``)
EPISODE_KEYS = ("episode", "seed", "success", "subtasks_completed", "subtasks_total", "advancement",
                "termination", "steps", "wall_time_s")
_IGNORED_ON_RESUME = {"created_at", "host", "python", "type"}
_AGENT_IGNORED = {"distribution", "label"}


def now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def specs_digest(specs: Sequence[EpisodeSpec]) -> str:
    text = json.dumps([s.to_dict() for s in specs], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def make_header(*, agent: Mapping[str, Any], setting: Mapping[str, Any], key: str, env: Mapping[str, Any],
                limits: Mapping[str, Any], base_seed: int, specs: Sequence[EpisodeSpec],
                protocol: Mapping[str, Any], episode_range: tuple[int, int] | None = None,
                seed_set: str = DEFAULT_SEED_SET, run_label: str | None = None,
                provenance: Mapping[str, Any] | None = None,
                init_states: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The header line of a new results file (see the module docstring).

    ``provenance``: ``agent_code``, ``agent_config``, ``model_digest``
    (:func:`hanoi_env.benchmark.run.provenance.run_provenance`); None leaves them out.
    ``init_states``: the init-state file the episodes start from (``file``, ``sha256``); None
    (seeded resets) leaves the key out.
    """
    from hanoi_env import __version__

    shard = {} if episode_range is None else {"episode_range": [int(episode_range[0]), int(episode_range[1])]}
    prov = {k: provenance.get(k) for k in PROVENANCE_KEYS} if provenance is not None else {}
    return {**shard,
        "type": "header", "format": FORMAT, "version": VERSION, "hanoi_env_version": __version__,
        "created_at": now(), "agent": dict(agent), "run_label": run_label, **prov,
        "setting": dict(setting), "key": key,
        "protocol": dict(protocol), "env": dict(env),
        "limits": dict(limits), "seed_set": seed_set, "base_seed": base_seed, "episodes": len(specs),
        "seeds": [s.seed for s in specs], "specs_sha256": specs_digest(specs),
        "host": socket.gethostname(), "python": platform.python_version(),
        **({"init_states": dict(init_states)} if init_states is not None else {}),
    }


def seed_set_of(header: Mapping[str, Any]) -> str:
    """The seed set of a results header (files written before seed sets: ``dev``)."""
    return str(header.get("seed_set") or DEFAULT_SEED_SET)


def run_label_of(header: Mapping[str, Any]) -> str | None:
    """The ``--label`` of a results header (None: unlabelled)."""
    label = header.get("run_label")
    return str(label) if label else None


def _dumps(record: Mapping[str, Any]) -> str:
    try:
        return json.dumps(record, allow_nan=False, separators=(",", ":"))
    except ValueError as err:
        raise ValueError(f"results record has a NaN or infinite value: {err}") from err


@dataclass
class ResultsFile:
    """A parsed results file: its header, episodes sorted by index, and segments."""

    path: Path
    header: dict[str, Any]
    episodes: list[dict[str, Any]] = field(default_factory=list)
    segments: list[dict[str, Any]] = field(default_factory=list)
    dropped_partial_line: bool = False
    unterminated: bool = False  # the file does not end with a newline (appending needs a rewrite)

    @property
    def done(self) -> set[int]:
        return {r["episode"] for r in self.episodes}

    @property
    def episode_range(self) -> tuple[int, int]:
        """The indices this file is for: ``[A, B)`` of a shard, else ``[0, episodes)``."""
        return episode_range_of(self.header)

    @property
    def complete(self) -> bool:
        a, b = self.episode_range
        return len(self.episodes) == b - a


def episode_range_of(header: Mapping[str, Any]) -> tuple[int, int]:
    """``header``'s ``episode_range`` (a shard's ``[A, B)``), else all its episodes."""
    r = header.get("episode_range")
    return (int(r[0]), int(r[1])) if r is not None else (0, int(header["episodes"]))


def protocol_name(header: Mapping[str, Any]) -> str:
    """The name of the evaluation protocol a results header was recorded under."""
    return str((header.get("protocol") or {}).get("name"))


def _version_error(header: Mapping[str, Any], where: str) -> ResultsVersionError:
    version = header.get("version")
    why = ""
    if isinstance(version, int) and version < 2:
        why = (" (version 2 records the evaluation protocol, --protocol, which changes what an episode row "
               "means; this file predates it)")
    return ResultsVersionError(
        f"{where}: written in {FORMAT} version {version!r} (by hanoi-env "
        f"{header.get('hanoi_env_version', '?')}); this hanoi-env reads version {VERSION} only{why}. "
        "Re-run the episodes with this hanoi-env: delete the file (or pass --overwrite to hanoi-bench run) "
        "and run them again; or report it with the hanoi-env version that wrote it."
    )


def check_header(header: Any, where: str) -> dict[str, Any]:
    if not isinstance(header, dict) or header.get("type") != "header" or header.get("format") != FORMAT:
        found = header.get("format", header.get("type")) if isinstance(header, dict) else type(header).__name__
        raise ResultsFormatError(f"{where}: not a {FORMAT} file (first line has format {found!r})")
    if header.get("version") != VERSION:
        raise _version_error(header, where)
    for key in ("agent", "setting", "key", "protocol", "episodes", "seeds"):
        if key not in header:
            raise ResultsFormatError(f"{where}: header lacks {key!r}")
    r = header.get("episode_range")
    if r is not None and not (isinstance(r, list) and len(r) == 2 and all(_count(x) for x in r)
                              and r[0] < r[1] <= header["episodes"]):
        raise ResultsFormatError(f"{where}: header 'episode_range' must be [A, B] with 0 <= A < B <= "
                                 f"{header['episodes']}, got {json.dumps(r)}")
    return header


_TERMINATIONS = ("success", "illegal_move", "no_progress", "time_limit", "agent_error")


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def non_finite_field(value: Any, field: str = "") -> str | None:
    """The dotted key path of the first NaN or infinite number in ``value``, or None."""
    if isinstance(value, float) and not math.isfinite(value):
        return field or "value"
    if isinstance(value, dict):
        items: Iterable[tuple[Any, Any]] = value.items()
    elif isinstance(value, list):
        items = enumerate(value)
    else:
        return None
    for key, sub in items:
        if (found := non_finite_field(sub, f"{field}.{key}" if field else str(key))) is not None:
            return found
    return None


def _episode_problem(rec: Mapping[str, Any]) -> str | None:
    """Why an episode row cannot be reported (a field and what it must be), or None."""
    if (where := non_finite_field(rec)) is not None:
        return f"field {where!r} is NaN or infinite (results files hold finite numbers only)"
    checks: list[tuple[str, bool, str]] = [
        ("success", isinstance(rec["success"], bool), "true or false"),
        ("subtasks_completed", _count(rec["subtasks_completed"]), "an integer >= 0"),
        ("subtasks_total", _count(rec["subtasks_total"]), "an integer >= 0"),
        ("advancement", _number(rec["advancement"]) and 0 <= rec["advancement"] <= 1, "a number in [0, 1]"),
        ("termination", rec["termination"] in _TERMINATIONS, f"one of {', '.join(_TERMINATIONS)}"),
        ("steps", _count(rec["steps"]), "an integer >= 0"),
        ("wall_time_s", _number(rec["wall_time_s"]) and rec["wall_time_s"] >= 0, "a number of seconds >= 0"),
    ]
    for key in ("agent_time_s", "sim_time_s"):
        if rec.get(key) is not None:
            checks.append((key, _number(rec[key]) and rec[key] >= 0, "a number of seconds >= 0 or null"))
    for key, ok, must in checks:
        if not ok:
            return f"field {key!r} must be {must}, got {json.dumps(rec[key])}"
    return None


def read_results(path: Path | str) -> ResultsFile:
    """Parse a results file; raises :class:`ResultsFormatError` (or ``ResultsVersionError``)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise ResultsFormatError(f"cannot read results file {path}: {err.strerror or err}") from err
    except UnicodeDecodeError as err:
        raise ResultsFormatError(f"{path} is not a {FORMAT} file: not UTF-8 text (byte {err.start} is "
                                 f"0x{err.object[err.start]:02x}; a binary file?)") from err
    lines = text.split("\n")
    unterminated = bool(lines[-1].strip())  # the last line has no newline: the writer was killed
    partial = False
    records: list[tuple[int, Any]] = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            records.append((n, json.loads(line)))
        except json.JSONDecodeError as err:
            if n == len(lines) and unterminated:
                partial = True  # killed mid-line: dropped
                continue
            raise ResultsFormatError(f"{path}:{n}: not valid JSON ({err.msg})") from err
    if not records:
        raise ResultsFormatError(f"{path}: empty file, not a {FORMAT} file")
    header = check_header(records[0][1], str(path))
    rf = ResultsFile(path, header, dropped_partial_line=partial, unterminated=unterminated)
    seen: dict[int, int] = {}
    for n, rec in records[1:]:
        kind = rec.get("type") if isinstance(rec, dict) else None
        if kind == "episode":
            missing = [k for k in EPISODE_KEYS if k not in rec]
            if missing:
                raise ResultsFormatError(f"{path}:{n}: episode record lacks {missing}")
            i = rec["episode"]
            lo, hi = episode_range_of(header)
            if not isinstance(i, int) or isinstance(i, bool) or not lo <= i < hi:
                raise ResultsFormatError(f"{path}:{n}: episode index {i!r} outside {lo}..{hi - 1}")
            if i in seen:
                raise ResultsFormatError(f"{path}:{n}: episode {i} recorded twice (first on line {seen[i]})")
            if rec["seed"] != header["seeds"][i]:
                raise ResultsFormatError(
                    f"{path}:{n}: episode {i} has seed {rec['seed']}, the header says {header['seeds'][i]}"
                )
            if (problem := _episode_problem(rec)) is not None:
                raise ResultsFormatError(f"{path}:{n}: episode {i}: {problem}; fix or delete the line "
                                         "(hanoi-bench run --resume then runs that episode again)")
            seen[i] = n
            rf.episodes.append(rec)
        elif kind == "segment":
            rf.segments.append(rec)
        else:
            raise ResultsFormatError(f"{path}:{n}: unknown record type {kind!r}")
    rf.episodes.sort(key=lambda r: r["episode"])
    return rf


_ABSENT = object()


def _show(value: Any) -> str:
    return "(absent)" if value is _ABSENT else json.dumps(value)


def _value_differences(key: str, a: Any, b: Any, out: list[str]) -> None:
    """``key: file A vs this run B`` for each differing leaf (nested objects by dotted key)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for sub in sorted(set(a) | set(b), key=str):
            x, y = a.get(sub, _ABSENT), b.get(sub, _ABSENT)
            if x != y:
                _value_differences(f"{key}.{sub}", x, y, out)
    else:
        out.append(f"{key}: file {_show(a)} vs this run {_show(b)}")


def header_differences(old: Mapping[str, Any], new: Mapping[str, Any], ignore: Iterable[str] = ()) -> list[str]:
    """What differs between two headers in the keys that ``--resume`` requires to match.

    Nested objects (``env``, ``agent``, ``protocol``, ...) name only their differing keys
    (``env.no_progress_limit: file 30 vs this run 750``); ``ignore`` skips more top-level keys.
    The provenance keys are compared by :func:`~hanoi_env.benchmark.run.provenance.provenance_differences`.
    """
    diffs: list[str] = []
    defaults = {"seed_set": DEFAULT_SEED_SET, "run_label": None}  # absent from files written before them
    old, new = {**defaults, **old}, {**defaults, **new}
    for key in sorted((set(old) | set(new)) - _IGNORED_ON_RESUME - set(PROVENANCE_KEYS) - set(ignore)):
        a, b = old.get(key, _ABSENT), new.get(key, _ABSENT)
        if key == "protocol" and isinstance(a, dict) and isinstance(b, dict) and "cap_reference_moves" not in a:
            # files from before the scaled cap: what binds is env.max_episode_steps, compared on its own
            a = {**a, "cap_reference_moves": b.get("cap_reference_moves")}
        if key == "agent" and isinstance(a, dict) and isinstance(b, dict):
            a = {k: v for k, v in a.items() if k not in _AGENT_IGNORED}
            b = {k: v for k, v in b.items() if k not in _AGENT_IGNORED}
        if a == b:
            continue
        if key == "seeds" and isinstance(a, list) and isinstance(b, list):
            diffs.append(f"seeds: file has {len(a)} seeds from {(a or [None])[0]}, "
                         f"this run {len(b)} from {(b or [None])[0]}")
        elif key == "specs_sha256":
            diffs.append("specs_sha256: the episodes' start and goal configurations differ")
        else:
            _value_differences(key, a, b, diffs)
    return diffs


_EXTENSION_KEYS = {"episodes", "seeds", "specs_sha256"}


def _extends(old: Mapping[str, Any], new: Mapping[str, Any], specs: Sequence[EpisodeSpec] | None) -> bool:
    """True when ``new`` is ``old`` with more episodes: the same seeds and specs first (``--resume``)."""
    n_old, n_new = old.get("episodes"), new.get("episodes")
    if specs is None or not isinstance(n_old, int) or not isinstance(n_new, int) or n_new <= n_old:
        return False
    if old.get("episode_range") is not None or new.get("episode_range") is not None:
        return False
    return (list(new.get("seeds") or [])[:n_old] == list(old.get("seeds") or [])
            and specs_digest(list(specs)[:n_old]) == old.get("specs_sha256"))


def _check_same_protocol(path: Path, old: Mapping[str, Any], new: Mapping[str, Any]) -> None:
    theirs, ours = protocol_name(old), protocol_name(new)
    if theirs != ours:
        raise ProtocolMismatchError(
            f"cannot resume {path}: it was recorded under the {theirs!r} evaluation protocol, this run uses "
            f"{ours!r}; one file never mixes protocols. Pass --protocol {theirs} to continue it, or run the "
            f"{ours!r} protocol into another --out (or --overwrite this file)."
        )


def check_results_file(path: Path | str, header: Mapping[str, Any], *, resume: bool = False,
                       overwrite: bool = False, specs: Sequence[EpisodeSpec] | None = None,
                       allow_mixed: bool = False) -> ResultsFile | None:
    """What :class:`ResultsWriter` would find at ``path``, checked without writing anything.

    Returns the existing file to resume (None: a new file will be written); raises
    :class:`ResultsExistError` (exists, neither ``resume`` nor ``overwrite``), a
    :class:`ResultsVersionError`, :class:`ProtocolMismatchError` or
    :class:`ResumeMismatchError` (the differing header keys). Given ``specs`` (the run's
    episode list), a file of the same run with fewer episodes is resumable: the run is
    extended to ``len(specs)`` episodes. A file whose agent provenance (code commit,
    ``model_digest``, ``agent_config``) differs raises :class:`ProvenanceMismatchError`
    unless ``allow_mixed``; a file that records none is resumed.
    """
    path = Path(path)
    if not (path.exists() and path.stat().st_size > 0) or overwrite:
        return None
    if not resume:
        raise ResultsExistError(
            f"results file {path} exists; pass --resume to continue it or --overwrite to start over"
        )
    try:
        existing = read_results(path)
    except ResultsVersionError as err:
        raise ResultsVersionError(f"cannot resume: {err}") from err
    _check_same_protocol(path, existing.header, header)
    diffs = header_differences(existing.header, header)
    mixed = provenance_differences(existing.header, header)
    extension = bool(diffs) and set(d.split(":", 1)[0] for d in diffs) <= _EXTENSION_KEYS and _extends(
        existing.header, header, specs)
    if mixed and not allow_mixed and (extension or not diffs):
        raise ProvenanceMismatchError(
            f"cannot resume {path}: its episodes were run by another build of the agent:\n  - "
            + "\n  - ".join(mixed)
            + "\nRun the same code, model and configuration, another --out or --label, --overwrite, or pass "
            "--allow-mixed to append anyway (each segment records its provenance; reports say which rows "
            "came from what)."
        )
    if extension:
        return existing
    if diffs:
        hint = ""
        n_old, n_new = existing.header.get("episodes"), header.get("episodes")
        if isinstance(n_old, int) and isinstance(n_new, int) and n_new < n_old:
            hint = (f"\n--resume extends a run to more episodes but never shrinks one: pass --episodes {n_old} "
                    "(or more) to continue it.")
        raise ResumeMismatchError(
            f"cannot resume {path}: it was recorded with different settings:\n  - "
            + "\n  - ".join(diffs) + hint
            + "\nUse the same arguments as that run, another --out, or --overwrite."
        )
    return existing


class ResultsWriter:
    """Appends records to a results file, one fsync'ed line each; its only writer.

    Opening takes the file's lock (:class:`~hanoi_env.benchmark.run.locking.ResultsLock`):
    another writer of the same file raises :class:`ResultsLockedError` at once. A missing
    or empty file gets ``header``. An existing one needs ``resume`` (its header must match,
    see :func:`check_results_file`; a partial last line is removed; :attr:`done` lists the
    finished episodes) or ``overwrite``. With ``specs``, a resumed file of the same run with
    fewer episodes is extended: its header is rewritten with ``header``'s ``episodes``,
    ``seeds`` and ``specs_sha256`` and :attr:`extended_from` is the old episode count.

    ``overwrite`` keeps the old file until the new run has something better: the new
    records go to ``PATH.overwrite`` and replace the old file once the first new episode
    is written, or at :meth:`close` (the run ended); :meth:`abandon` (a run that failed
    before its first episode) drops them and leaves the old file as it was.
    """

    def __init__(self, path: Path | str, header: Mapping[str, Any], *, resume: bool = False,
                 overwrite: bool = False, specs: Sequence[EpisodeSpec] | None = None,
                 allow_mixed: bool = False) -> None:
        from hanoi_env.benchmark.run.locking import ResultsLock

        self.path = Path(path)
        self.header = dict(header)
        self.existing: ResultsFile | None = None
        self.created = False  # True when this writer created the file
        self.extended_from: int | None = None
        self._f: TextIO | None = None
        self._pending: Path | None = None  # an --overwrite not yet promoted over the old file
        self._lock = ResultsLock(self.path).acquire()
        try:
            existing = check_results_file(self.path, self.header, resume=resume, overwrite=overwrite, specs=specs,
                                          allow_mixed=allow_mixed)
            if existing is not None:
                self.existing = existing
                if existing.header["episodes"] != self.header["episodes"]:
                    self.extended_from = existing.header["episodes"]
                    existing.header = {**existing.header, **{k: self.header[k] for k in _EXTENSION_KEYS}}
                    self._rewrite(existing)
                elif existing.unterminated:
                    self._rewrite(existing)
                self.header = existing.header
                target = self.path
            else:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                if self.path.exists() and self.path.stat().st_size > 0:  # --overwrite: keep it until replaced
                    self._pending = target = self.path.with_name(self.path.name + ".overwrite")
                else:
                    self.created, target = True, self.path
                with open(target, "w") as f:
                    f.write(_dumps(self.header) + "\n")
                    f.flush()
                    os.fsync(f.fileno())
            self._f = open(target, "a")  # noqa: SIM115  (kept open; closed in close())
        except BaseException:
            self._lock.release()
            raise

    def _promote(self) -> None:
        """The overwriting run replaces the old file (atomically)."""
        if self._pending is not None:
            os.replace(self._pending, self.path)
            self._pending = None
            self.created = True

    def _rewrite(self, existing: ResultsFile) -> None:
        tmp = self.path.with_suffix(self.path.suffix + ".tmp")
        with open(tmp, "w") as f:
            for rec in [existing.header, *existing.episodes, *existing.segments]:
                f.write(_dumps(rec) + "\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)

    @property
    def done(self) -> set[int]:
        return self.existing.done if self.existing is not None else set()

    def write(self, record: Mapping[str, Any]) -> None:
        if self._f is None:
            raise ValueError(f"results writer for {self.path} is closed")
        self._f.write(_dumps(record) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())
        if record.get("type") == "episode":
            self._promote()  # the open file follows the rename

    def close(self) -> None:
        """Close the file (an overwrite replaces the old file now, if it has not yet) and
        release the lock."""
        self._finish(keep=True)

    def abandon(self) -> None:
        """Close a run that wrote no episode: an overwrite leaves the old file as it was, and
        a file this writer created is removed."""
        self._finish(keep=False)

    @property
    def pending(self) -> bool:
        """An ``overwrite`` whose new records have not yet replaced the old file."""
        return self._pending is not None

    def _finish(self, keep: bool) -> None:
        try:
            if self._f is not None:
                self._f.close()
                self._f = None
            if self._pending is not None:
                if keep:
                    self._promote()
                else:
                    self._pending.unlink(missing_ok=True)
                    self._pending = None
            elif not keep and self.created:
                self.path.unlink(missing_ok=True)
        finally:
            self._lock.release()

    def __enter__(self) -> ResultsWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _first_line_format(path: Path) -> str | None:
    """The ``format`` named by a file's first line, or a short description of what it is instead."""
    try:
        with open(path, "rb") as f:
            first = f.readline(1 << 20)
    except OSError as err:
        return f"unreadable: {err.strerror or err}"
    if not first.strip():
        return "empty first line"
    try:
        doc = json.loads(first)
    except (json.JSONDecodeError, UnicodeDecodeError):
        return "first line is not JSON"
    if isinstance(doc, dict) and doc.get("format") == FORMAT:
        return None
    found = doc.get("format", doc.get("type")) if isinstance(doc, dict) else type(doc).__name__
    return f"first line has format {found!r}"


def find_result_paths(paths: Iterable[Path | str]) -> tuple[list[Path], list[str]]:
    """Files named, plus the results files among ``*.jsonl`` inside folders named (sorted).

    A ``*.jsonl`` in a folder that is not a results file (``plan_verdicts.jsonl``, a plans
    file, ...) is skipped; the second list says which and why. A file named explicitly is
    always returned (reading it then says what is wrong).
    """
    out: list[Path] = []
    skipped: list[str] = []
    for p in map(Path, paths):
        if not p.is_dir():
            out.append(p)
            continue
        for f in sorted(p.rglob("*.jsonl")):
            why = _first_line_format(f)
            if why is None:
                out.append(f)
            else:
                skipped.append(f"{f}: not a {FORMAT} file ({why}); skipped")
    return out, skipped

