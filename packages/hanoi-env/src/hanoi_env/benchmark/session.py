"""One benchmark run: an agent on a setting, N fixed episodes, streamed to a results file.

:func:`run_benchmark` resolves the agent, computes the episode list under the evaluation
protocol (``RunOptions.protocol``, default ``paper``: :mod:`hanoi_env.benchmark.protocols`),
opens (or resumes) the results file ``OUT/<agent>_<setting>.jsonl``, runs the episodes
not yet in it through the chosen executor, writes each row the moment it arrives, and
finally writes a ``segment`` record (with the run's energy and power trace). Ctrl-C keeps
every finished episode; ``--resume`` continues from there (under the same protocol only).
"""

from __future__ import annotations

import re
import time
from collections.abc import Mapping
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hanoi_env.benchmark.agents import resolve_agent
from hanoi_env.benchmark.energy import EnergySession, energy_unavailable, summarise_window
from hanoi_env.benchmark.errors import AgentUnavailableError, UsageError
from hanoi_env.benchmark.interrupts import deferred_sigint, raise_if_interrupted
from hanoi_env.benchmark.parallel import make_executor
from hanoi_env.benchmark.protocols import DEFAULT_PROTOCOL, Protocol, get_protocol
from hanoi_env.benchmark.results import ResultsWriter, make_header, now
from hanoi_env.benchmark.runner import EnvConfig, EpisodeLimits, WorkerConfig
from hanoi_env.benchmark.settings import check_start, episode_specs, get_setting, setting_key

__all__ = ["RunOptions", "RunSummary", "check_out_dir", "results_path", "run_benchmark"]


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
    video: int = 0
    camera_size: int = 256
    max_steps: int | None = None
    max_seconds: float | None = None
    no_progress_limit: int | None = None  # None: the protocol's (750); lower only to test the harness quickly
    progress: bool = True
    protocol: str | Protocol = DEFAULT_PROTOCOL

    def __post_init__(self) -> None:
        get_protocol(self.protocol)  # an unknown name fails here, before any work
        if self.resume and self.overwrite:
            raise UsageError("--resume and --overwrite exclude each other")
        if isinstance(self.video, bool) or not isinstance(self.video, int) or self.video < 0:
            raise UsageError(f"--video must be an integer >= 0, got {self.video!r}")
        check_out_dir(self.out)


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


def results_path(out: Path | str, agent: str, key: str) -> Path:
    """``OUT/<agent>_<setting key>.jsonl``."""
    return Path(out) / f"{_safe(agent)}_{key}.jsonl"


def _concurrency_reason(executor) -> str | None:
    if executor.mode == "processes":
        return (f"episodes ran concurrently in {executor.workers} worker processes, so per-episode energy "
                "cannot be separated; the segment record has the whole run's energy")
    if executor.mode == "ray":
        return (f"episodes ran on Ray ({executor.address}), so per-episode energy cannot be separated; "
                "the segment record has this machine's energy only")
    return None


def run_benchmark(opts: RunOptions, energy: EnergySession) -> RunSummary:
    """Run (or resume) one agent on one setting; see the module docstring."""
    ref = resolve_agent(opts.agent, opts.agent_options)
    reason = ref.availability()
    if reason is not None:
        raise AgentUnavailableError(f"agent {ref.name!r} cannot run here: {reason}")
    req = ref.requirements()
    setting = get_setting(opts.setting)
    start = check_start(opts.start)
    key = setting_key(setting.name, start)
    protocol = get_protocol(opts.protocol)
    specs = episode_specs(setting, start, opts.episodes, opts.seed, protocol)
    env_cfg = EnvConfig.for_agent(setting, req, opts.camera_size, opts.no_progress_limit, protocol)
    limits = EpisodeLimits(opts.max_steps, opts.max_seconds)
    label = ref.label()
    header = make_header(
        agent={**ref.to_dict(), "label": label, **req.to_dict()},
        setting={**setting.to_dict(), "start": start}, key=key, env=env_cfg.to_dict(),
        limits=limits.to_dict(), base_seed=opts.seed, specs=specs, protocol=protocol.to_dict(),
    )
    path = results_path(opts.out, ref.name, key)
    writer = ResultsWriter(path, header, resume=opts.resume, overwrite=opts.overwrite)
    done = writer.done
    todo = [s for s in specs if s.index not in done]
    old_rows = writer.existing.episodes if writer.existing else []
    successes = sum(bool(r["success"]) for r in old_rows)
    terminations: dict[str, int] = {}
    _count(old_rows, terminations)
    old_error = next((m for r in old_rows if (m := _error_message(r))), None)
    worker_cfg = WorkerConfig(
        ref, env_cfg, limits, video_dir=str(Path(opts.out) / "videos"),
        video_episodes=frozenset(range(min(opts.video, len(specs)))), video_prefix=f"{_safe(ref.name)}_{key}_ep",
    )
    if not todo:
        writer.close()
        return RunSummary(path, label, key, len(done), 0, successes, "completed", terminations, 0, old_error)

    executor = make_executor(worker_cfg, workers=opts.workers, ray_address=opts.ray,
                             energy=energy if energy.available else None)
    per_episode_reason = _concurrency_reason(executor) or energy.reason or "energy not measured"
    from tqdm import tqdm

    bar = tqdm(total=len(specs), initial=len(done), desc=f"{ref.name} {key}", unit="ep",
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
            for row in executor.run(todo):
                if "energy" not in row:
                    row["energy"] = energy_unavailable(per_episode_reason)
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
            "energy": summarise_window(result) if result is not None else energy_unavailable(energy.reason or "not measured"),
            "power_trace": energy.power_trace(result.start_s, result.start_s + result.duration_s) if result is not None else {},
        }
        if ran or status != "failed":
            writer.write(segment)
        writer.close()
        if not ran and status == "failed" and writer.created:
            path.unlink(missing_ok=True)  # nothing ran (e.g. the agent failed to build): leave no file
    return RunSummary(path, label, key, len(done) + len(ran), len(ran), successes, status, terminations,
                      len(new_errors), new_errors[0] if new_errors else old_error)
