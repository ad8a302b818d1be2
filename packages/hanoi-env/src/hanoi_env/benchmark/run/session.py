"""One benchmark run: an agent on a setting, N fixed episodes, streamed to a results file.

:func:`run_benchmark` resolves the agent, computes the episode list under the evaluation
protocol (``RunOptions.protocol``, default ``paper``: :mod:`hanoi_env.benchmark.protocols`),
opens (or resumes) the results file ``OUT/<agent>_<setting>.jsonl``, runs the episodes
not yet in it through the chosen executor, writes each row the moment it arrives, and
finally writes a ``segment`` record (with the run's energy and power trace). Ctrl-C keeps
every finished episode; ``--resume`` continues from there (under the same protocol only),
or extends the run when ``--episodes`` grew. :func:`prepare_run` does every check of a run
without running it, so that a multi-setting run (or ``reproduce``) checks all its runs
before the first episode. ``RunOptions.episode_range`` runs a shard of the episode list.
Each row records how it ran (``concurrency``: mode, workers, CPUs).

``RunOptions.seed_set`` picks the development or the reserved test seeds
(:data:`~hanoi_env.benchmark.settings.SEED_SETS`); ``label`` names a configuration of the
agent. Both go in the header and the file name. :func:`prepare_run` builds the agent once
to record its provenance (:func:`~hanoi_env.benchmark.run.provenance.run_provenance`: code
commit, ``agent_config``, ``model_digest``) in the header before any episode; ``--resume``
refuses another provenance unless ``allow_mixed``. Every segment records the provenance of
the invocation that ran it and every episode row its digest (``provenance_sha256``),
which must be the run's: a worker that built another agent stops the run.
"""

from __future__ import annotations

import os
import re
import time
from collections.abc import Mapping
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hanoi_env.benchmark.agents import AgentRef, resolve_agent
from hanoi_env.benchmark.errors import AgentUnavailableError, ProvenanceMismatchError, UsageError
from hanoi_env.benchmark.protocols import DEFAULT_PROTOCOL, Protocol, get_protocol
from hanoi_env.benchmark.results import (
    ResultsFile,
    ResultsWriter,
    check_results_file,
    make_header,
    now,
)
from hanoi_env.benchmark.run.energy import EnergySession, energy_unavailable, summarise_window
from hanoi_env.benchmark.run.episode import EpisodeLimits
from hanoi_env.benchmark.run.interrupts import deferred_sigint, raise_if_interrupted
from hanoi_env.benchmark.run.locking import ResultsLockedError, lock_holder
from hanoi_env.benchmark.run.parallel import DEFAULT_RAY_TIMEOUT_S, make_executor
from hanoi_env.benchmark.run.provenance import describe_provenance, provenance_digest, run_provenance
from hanoi_env.benchmark.run.runner import EnvConfig, WorkerConfig
from hanoi_env.benchmark.settings import (
    DEFAULT_SEED_SET,
    EpisodeSpec,
    check_seed_set,
    check_start,
    episode_specs,
    get_setting,
    setting_key,
)

__all__ = [
    "PreparedRun",
    "RunOptions",
    "RunSummary",
    "check_episode_range",
    "check_label",
    "check_out_dir",
    "parse_episode_range",
    "prepare_run",
    "results_path",
    "run_benchmark",
]


@dataclass
class RunOptions:
    """Arguments of one run (the ``hanoi-bench run`` options for one setting)."""

    agent: str
    setting: str
    agent_options: Mapping[str, Any] = field(default_factory=dict)
    start: str = "tower"
    episodes: int = 50
    seed: int = 0
    out: Path = Path("results")
    resume: bool = False
    overwrite: bool = False
    workers: int = 1
    ray: str | None = None
    ray_timeout: float = DEFAULT_RAY_TIMEOUT_S  # seconds to wait for the Ray head to accept a connection
    video: int = 0
    camera_size: int = 256
    max_steps: int | None = None
    max_seconds: float | None = None
    no_progress_limit: int | None = None  # None: the protocol's (750); lower only to test the harness quickly
    progress: bool = True
    protocol: str | Protocol = DEFAULT_PROTOCOL
    episode_range: tuple[int, int] | None = None  # a shard: episodes A..B-1 of the list (``--episode-range``)
    seed_set: str = DEFAULT_SEED_SET  # ``dev`` or the reserved ``test`` seeds (``--seed-set``)
    label: str | None = None  # a configuration of the agent (``--label``): header, file name, report rows
    allow_mixed: bool = False  # ``--resume`` onto a file of another agent provenance (``--allow-mixed``)
    # episodes start from an init-state file's states (``--init-states FILE``, or "shipped": the
    # file of each setting shipped with hanoi-env); None: the seeded resets
    init_states: str | Path | None = None

    def __post_init__(self) -> None:
        get_protocol(self.protocol)  # an unknown name fails here, before any work
        check_seed_set(self.seed_set)
        self.label = check_label(self.label)
        if self.allow_mixed and not self.resume:
            raise UsageError("--allow-mixed only goes with --resume (it lets a run append to a results file "
                             "of another agent commit, model or configuration)")
        if self.resume and self.overwrite:
            raise UsageError("--resume and --overwrite exclude each other")
        if isinstance(self.video, bool) or not isinstance(self.video, int) or self.video < 0:
            raise UsageError(f"--video must be an integer >= 0, got {self.video!r}")
        check_out_dir(self.out)
        if not (isinstance(self.ray_timeout, int | float) and 0 < self.ray_timeout < float("inf")):
            raise UsageError(f"--ray-timeout must be a positive number of seconds, got {self.ray_timeout!r}")


@dataclass
class RunSummary:
    """What one run left in its results file, and what this call added."""

    path: Path
    label: str
    key: str
    episodes: int  # in the file now
    new: int  # run by this call
    successes: int
    status: str
    terminations: dict[str, int] = field(default_factory=dict)  # termination -> count, episodes in the file
    new_agent_errors: int = 0  # episodes of this call that ended in agent_error
    first_error: str | None = None  # message of the first agent_error of this call (else of the file)

    @property
    def all_new_failed(self) -> bool:
        """True when this call ran episodes and every one ended in ``agent_error``."""
        return self.new > 0 and self.new_agent_errors == self.new


def check_out_dir(path: Path | str, option: str = "--out") -> Path:
    """``path`` as a folder to write into: raise :class:`UsageError` when it, or a parent, is a file."""
    path = Path(path)
    for p in (path, *path.parents):
        if p.exists() or p.is_symlink():
            if not p.is_dir():
                what = "is an existing file" if p == path else f"is inside {p}, an existing file"
                raise UsageError(f"{option} {path} {what}; {option} must name a folder")
            break
    return path


def _count(rows: list[dict[str, Any]], terminations: dict[str, int]) -> None:
    for r in rows:
        t = str(r.get("termination"))
        terminations[t] = terminations.get(t, 0) + 1


def _error_message(row: Mapping[str, Any]) -> str | None:
    err = row.get("error")
    if row.get("termination") != "agent_error":
        return None
    return str(err.get("message")) if isinstance(err, dict) and err.get("message") else "agent error (no message)"


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "-", name).strip("-") or "agent"


def check_label(label: str | None) -> str | None:
    """``--label`` stripped; :class:`UsageError` unless it has a letter or digit and no line break."""
    if label is None:
        return None
    if not isinstance(label, str) or "\n" in label or "\r" in label or not re.search(r"[A-Za-z0-9]", label):
        raise UsageError(f"--label must be one line of text with at least one letter or digit (e.g. full, "
                         f"no-recovery), got {label!r}")
    return label.strip()


def _stem(agent: str, key: str, label: str | None, seed_set: str) -> str:
    named = _safe(agent) + (f"-{_safe(label)}" if label else "")
    return f"{named}_{key}" + ("" if seed_set == DEFAULT_SEED_SET else f"_{seed_set}")


def results_path(out: Path | str, agent: str, key: str, episode_range: tuple[int, int] | None = None, *,
                 label: str | None = None, seed_set: str = DEFAULT_SEED_SET) -> Path:
    """``OUT/<agent>[-<label>]_<setting key>[_test].jsonl``; a shard adds ``_ep<A>-<B>``.

    ``_test``: the reserved test seeds (``--seed-set test``), so they never share a file with dev seeds.
    """
    shard = "" if episode_range is None else f"_ep{episode_range[0]}-{episode_range[1]}"
    return Path(out) / f"{_stem(agent, key, label, seed_set)}{shard}.jsonl"


def parse_episode_range(text: str) -> tuple[int, int]:
    """``A:B`` (episodes A to B-1 of the setting's list, as a Python slice) as ``(A, B)``."""
    a, sep, b = text.partition(":")
    try:
        if not sep:
            raise ValueError
        lo, hi = int(a) if a.strip() else 0, int(b)
    except ValueError:
        raise UsageError(f"--episode-range expects A:B (episodes A to B-1, e.g. 0:25), got {text!r}") from None
    return lo, hi


def check_episode_range(episode_range: tuple[int, int] | None, episodes: int) -> tuple[int, int] | None:
    """``episode_range`` checked against ``--episodes`` (None: every episode, not a shard)."""
    if episode_range is None:
        return None
    lo, hi = episode_range
    if not 0 <= lo < hi <= episodes:
        raise UsageError(f"--episode-range {lo}:{hi} must satisfy 0 <= A < B <= --episodes ({episodes}); "
                         f"e.g. 0:{(episodes + 1) // 2} and {(episodes + 1) // 2}:{episodes} for two shards")
    if (lo, hi) == (0, episodes):
        return None  # the whole list: an ordinary run
    return lo, hi


def _concurrency_reason(executor) -> str | None:
    if executor.mode == "processes":
        return (f"episodes ran concurrently in {executor.workers} worker processes, so per-episode energy "
                "cannot be separated; the segment record has the whole run's energy (reports divide it "
                "over the segment's episodes: run share)")
    if executor.mode == "ray":
        return (f"episodes ran on Ray ({executor.address}), so per-episode energy cannot be separated; "
                "the segment record has this machine's energy only (reports divide it over the segment's "
                "episodes: run share)")
    return None


@dataclass
class PreparedRun:
    """A run checked end to end before any episode: agent, episode list, header and results file."""

    opts: RunOptions
    ref: AgentRef
    label: str
    key: str
    specs: list[EpisodeSpec]  # the setting's whole episode list (``--episodes``)
    episode_range: tuple[int, int]  # the indices this run is for: ``--episode-range``, else all
    header: dict[str, Any]
    path: Path
    worker_cfg: WorkerConfig
    existing: ResultsFile | None  # the file to resume, None: a new one
    provenance: dict[str, Any] = field(default_factory=dict)  # this invocation's agent_code/agent_config/model_digest

    @property
    def provenance_sha256(self) -> str:
        return provenance_digest(self.provenance)


def prepare_run(opts: RunOptions) -> PreparedRun:
    """Resolve and check everything of a run without running or writing anything.

    Raises what the run would raise before its first episode: an unknown or unavailable
    agent, a bad setting, start, protocol or range, and a results file that exists
    without ``--resume``/``--overwrite`` or cannot be resumed (another version, protocol
    or header).
    """
    ref = resolve_agent(opts.agent, opts.agent_options)
    reason = ref.availability()
    if reason is not None:
        raise AgentUnavailableError(f"agent {ref.name!r} cannot run here: {reason}")
    req = ref.requirements()
    setting = get_setting(opts.setting)
    start = check_start(opts.start)
    key = setting_key(setting.name, start)
    protocol = get_protocol(opts.protocol)
    specs = episode_specs(setting, start, opts.episodes, opts.seed, protocol, opts.seed_set)
    specs, init_doc = _with_init_states(specs, opts, setting.name, start, protocol.name)
    shard = check_episode_range(opts.episode_range, opts.episodes)
    env_cfg = EnvConfig.for_agent(setting, req, opts.camera_size, opts.no_progress_limit, protocol)
    limits = EpisodeLimits(opts.max_steps, opts.max_seconds)
    label = ref.label()
    path = results_path(opts.out, ref.name, key, shard, label=opts.label, seed_set=opts.seed_set)
    if (holder := lock_holder(path)) is not None:  # before the agent is built: a second writer fails at once
        raise ResultsLockedError.of(path, holder)
    provenance = run_provenance(ref)  # builds the agent once here: see hanoi_env.benchmark.run.provenance
    header = make_header(
        agent={**ref.to_dict(), "label": label, **req.to_dict()},
        setting={**setting.to_dict(), "start": start}, key=key, env=env_cfg.to_dict(),
        limits=limits.to_dict(), base_seed=opts.seed, specs=specs, protocol=protocol.to_dict(),
        episode_range=shard, seed_set=opts.seed_set, run_label=opts.label, provenance=provenance,
        init_states=init_doc,
    )
    existing = check_results_file(path, header, resume=opts.resume, overwrite=opts.overwrite, specs=specs,
                                  allow_mixed=opts.allow_mixed)
    worker_cfg = WorkerConfig(
        ref, env_cfg, limits, video_dir=str(Path(opts.out) / "videos"),
        video_episodes=frozenset(range(min(opts.video, len(specs)))),
        video_prefix=f"{_stem(ref.name, key, opts.label, opts.seed_set)}_ep",
    )
    return PreparedRun(opts, ref, label, key, specs, shard or (0, len(specs)), header, path, worker_cfg, existing,
                       provenance)


def _with_init_states(specs: list[EpisodeSpec], opts: RunOptions, setting: str, start: str,
                      protocol: str) -> tuple[list[EpisodeSpec], dict[str, str] | None]:
    """The run's specs with ``--init-states``' states, and the header's record of the file."""
    import hashlib

    from hanoi_env.benchmark.init_states import (
        apply_init_states,
        read_init_states,
        shipped_init_states,
    )

    if opts.init_states is None:
        return specs, None
    if str(opts.init_states) == "shipped":
        path = shipped_init_states(setting, start, opts.seed_set)
        if not path.exists():
            raise UsageError(f"no init-state file ships for {setting_key(setting, start)} on the {opts.seed_set} "
                             f"seeds ({path.name}); write one with hanoi-bench init-states")
    else:
        path = Path(opts.init_states)
    init = read_init_states(path)
    specs = apply_init_states(specs, init, setting, start, protocol, opts.seed_set, path)
    return specs, {"file": path.name, "sha256": hashlib.sha256(path.read_bytes()).hexdigest()[:16]}


def _check_row_provenance(row: dict[str, Any], prep: PreparedRun) -> None:
    """Raise :class:`ProvenanceMismatchError` unless the row's agent build is the run's."""
    doc = row.pop("provenance", None)
    if row.get("provenance_sha256") != prep.provenance_sha256:
        raise ProvenanceMismatchError(
            f"{row.get('worker')} built agent {prep.ref.name!r} as {describe_provenance(doc)}, not as this run's "
            f"{describe_provenance(prep.provenance)}: every worker needs the same agent code, model and "
            "configuration (its episode was not written)")


def run_benchmark(opts: RunOptions | PreparedRun, energy: EnergySession) -> RunSummary:
    """Run (or resume) one agent on one setting; see the module docstring.

    ``opts`` may be a :class:`PreparedRun` (from :func:`prepare_run`, so that several runs
    are checked before the first one starts).
    """
    prep = opts if isinstance(opts, PreparedRun) else prepare_run(opts)
    opts = prep.opts
    ref, label, key, path = prep.ref, prep.label, prep.key, prep.path
    writer = ResultsWriter(path, prep.header, resume=opts.resume, overwrite=opts.overwrite, specs=prep.specs,
                           allow_mixed=opts.allow_mixed)
    done = writer.done
    a, b = prep.episode_range
    todo = [s for s in prep.specs[a:b] if s.index not in done]
    old_rows = writer.existing.episodes if writer.existing else []
    successes = sum(bool(r["success"]) for r in old_rows)
    terminations: dict[str, int] = {}
    _count(old_rows, terminations)
    old_error = next((m for r in old_rows if (m := _error_message(r))), None)
    worker_cfg = prep.worker_cfg
    if not todo:
        writer.close()
        return RunSummary(path, label, key, len(done), 0, successes, "completed", terminations, 0, old_error)

    executor = make_executor(worker_cfg, workers=opts.workers, ray_address=opts.ray,
                             energy=energy if energy.available else None, ray_timeout_s=opts.ray_timeout)
    per_episode_reason = _concurrency_reason(executor) or energy.reason or "energy not measured"
    from tqdm import tqdm

    bar = tqdm(total=b - a, initial=len(done), desc=f"{ref.name} {key}", unit="ep",
               disable=not opts.progress, dynamic_ncols=True)
    segment_window = f"segment-{ref.name}-{key}-{time.monotonic_ns()}"
    energy.begin(segment_window)
    started_at, t0 = now(), time.perf_counter()
    ran: list[int] = []
    new_errors: list[str] = []
    status = "failed"
    try:
        # Serial runs step the simulator in this process: defer Ctrl-C to a safe point. With
        # workers the main thread only waits for rows, and Ctrl-C must stop that wait at once.
        with deferred_sigint() if executor.mode == "serial" else nullcontext(), executor:
            concurrency = {"mode": executor.mode, "workers": executor.workers,
                           "cpus": os.cpu_count() if executor.mode != "ray" else None}
            for row in executor.run(todo):
                _check_row_provenance(row, prep)
                if "energy" not in row:
                    row["energy"] = energy_unavailable(per_episode_reason)
                row["concurrency"] = concurrency
                writer.write(row)
                ran.append(row["episode"])
                successes += bool(row["success"])
                _count([row], terminations)
                if (message := _error_message(row)) is not None:
                    new_errors.append(message)
                bar.update(1)
                bar.set_postfix(success=f"{successes}/{len(done) + len(ran)}")
                raise_if_interrupted()  # after the row and its bookkeeping, never inside them
        status = "completed"
    except KeyboardInterrupt:
        status = "interrupted"
        raise
    finally:
        bar.close()
        result = energy.end_raw(segment_window)
        segment: dict[str, Any] = {
            "type": "segment", "started_at": started_at, "ended_at": now(), "status": status,
            "mode": executor.mode, "workers": executor.workers, "episodes": ran,
            "wall_time_s": round(time.perf_counter() - t0, 3), "idle": energy.idle,
            "energy": (summarise_window(result) if result is not None
                       else energy_unavailable(energy.reason or "not measured")),
            "power_trace": (energy.power_trace(result.start_s, result.start_s + result.duration_s)
                            if result is not None else {}),
            "provenance": {**prep.provenance, "sha256": prep.provenance_sha256},
        }
        if writer.extended_from is not None:
            segment["extended_from"] = writer.extended_from  # --resume with a larger --episodes
        if not ran and (status == "failed" or writer.pending):
            # nothing ran (e.g. the agent failed to build): leave no new file, and an
            # --overwrite leaves the old results as they were
            writer.abandon()
        else:
            writer.write(segment)
            writer.close()
    return RunSummary(path, label, key, len(done) + len(ran), len(ran), successes, status, terminations,
                      len(new_errors), new_errors[0] if new_errors else old_error)
