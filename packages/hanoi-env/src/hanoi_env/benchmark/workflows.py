"""The two end-to-end jobs: ``hanoi-bench demo`` and ``hanoi-bench reproduce``.

``demo`` (``make demo``): the best available agent (the NSM when its package is
installed and its trained artifacts exist, else the privileged scripted reference) on
``hanoi3`` for a few episodes, the first one recorded to MP4; prints the Table II rows
and writes the report. Fetches nothing.

``reproduce`` (``make reproduce``): the full protocol, every installed agent that can
run here on the standard settings (``move`` to ``hanoi5``; ``hanoi6``/``hanoi7`` by
name), 50 episodes each, resumable (re-running continues), then ``docs/RESULTS.md`` with
Table II, how episodes ended, Tables I/III/IV when training energy or plans files are
given, and the plots.

``reproduce`` takes the seed set (``seed_set``: ``dev``, or the reserved ``test`` seeds,
whose files are ``<agent>_<setting>_test.jsonl`` beside the dev ones) and ``allow_mixed``
(resume results of another agent build: :mod:`hanoi_env.benchmark.run.provenance`). Both
take the evaluation protocol (``protocol``, default ``paper``;
:mod:`hanoi_env.benchmark.protocols`) and name it in what they print and write.
"""

from __future__ import annotations

import os
import platform
import sys
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

from hanoi_env.benchmark.agents import installed_agents, resolve_agent
from hanoi_env.benchmark.errors import BenchmarkError, UnknownAgentError, UsageError
from hanoi_env.benchmark.plans.grading import load_plans
from hanoi_env.benchmark.protocols import DEFAULT_PROTOCOL, get_protocol
from hanoi_env.benchmark.report import check_training, write_report
from hanoi_env.benchmark.report.tables import to_latex, to_markdown, write_csv
from hanoi_env.benchmark.run.energy import open_energy
from hanoi_env.benchmark.run.parallel import DEFAULT_RAY_TIMEOUT_S, check_ray_address
from hanoi_env.benchmark.run.session import (
    RunOptions,
    RunSummary,
    check_out_dir,
    prepare_run,
    run_benchmark,
)
from hanoi_env.benchmark.settings import (
    DEFAULT_SEED_SET,
    STANDARD_SETTINGS,
    check_seed_set,
    episode_specs,
    get_setting,
)
from hanoi_env.spec import AGENTVIEW, WRIST

__all__ = ["DEMO_PREFERENCE", "best_agent", "demo", "reproduce"]

DEMO_PREFERENCE = ("nsm", "scripted")


def best_agent(preference: Sequence[str] = DEMO_PREFERENCE) -> tuple[str, list[str]]:
    """The first agent of ``preference`` installed and able to run here, and why others were skipped."""
    installed = installed_agents()
    skipped = []
    for name in preference:
        if name not in installed:
            skipped.append(f"{name}: not installed")
            continue
        try:
            reason = resolve_agent(name).availability()
        except BenchmarkError as err:
            reason = str(err)
        if reason is None:
            return name, skipped
        skipped.append(f"{name}: {reason}")
    raise UnknownAgentError("no agent can run here: " + "; ".join(skipped))


def machine_description() -> str:
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (f"{platform.node()}: {os.cpu_count()} CPUs ({cpu}), {platform.system()} {platform.release()}, "
            f"Python {platform.python_version()}")


def save_start_frames(out: Path, setting: str, seed: int, protocol: str = DEFAULT_PROTOCOL) -> list[Path]:
    """PNGs of the agentview and wrist cameras at the start of the setting's first episode."""
    import cv2
    import gymnasium as gym

    s = get_setting(setting)
    (spec,) = episode_specs(s, "tower", 1, seed, protocol)
    env = gym.make("HanoiRobosuite-v0", n_blocks=s.n_blocks, task=s.task)
    try:
        obs, _ = env.reset(seed=spec.seed, options=spec.reset_options())
    finally:
        env.close()
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for key, name in ((AGENTVIEW, "agentview_start.png"), (WRIST, "wrist_start.png")):
        cv2.imwrite(str(out / name), cv2.cvtColor(obs[key], cv2.COLOR_RGB2BGR))
        paths.append(out / name)
    return paths


def demo(out: Path, *, agent: str | None = None, setting: str = "hanoi3", episodes: int = 3, video: int = 1,
         idle_seconds: float = 5.0, seed: int = 0, energy: bool = True, progress: bool = True,
         protocol: str = DEFAULT_PROTOCOL) -> list[RunSummary]:
    """See the module docstring; returns the run summary."""
    t0 = time.perf_counter()
    get_protocol(protocol)  # an unknown name fails before any work
    if agent is None:
        agent, skipped = best_agent()
        for s in skipped:
            print(f"(skipped {s})")
    check_out_dir(out)
    prep = prepare_run(RunOptions(agent=agent, setting=setting, episodes=episodes, seed=seed, out=out / "results",
                                  overwrite=True, video=video, progress=progress, protocol=protocol))
    print(f"hanoi-bench demo: agent {agent!r} on {setting}, {episodes} episode(s), {video} recorded, "
          f"{protocol} protocol")
    for path in save_start_frames(out, setting, seed, protocol):
        print(f"start frame: {path}")
    with open_energy(energy) as session:
        if session.available and idle_seconds > 0:
            print(f"measuring idle power for {idle_seconds:g} s ...")
            session.measure_idle(idle_seconds)
        elif session.available:
            print("energy: no idle baseline (--idle-seconds 0)")
        else:
            print(f"energy: {session.reason}")
        summary = run_benchmark(prep, session)
    rep = write_report([summary.path], out / "report",
                       title=f"hanoi-bench demo: {summary.label} on {setting} ({protocol} protocol)")
    print()
    print(rep.table2_markdown)
    videos = sorted((out / "results" / "videos").glob("*.mp4"))
    print(f"results: {summary.path}")
    print(f"report:  {out / 'report' / 'report.md'} (+ table2.md/.tex/.csv, plots)")
    for v in videos:
        print(f"video:   {v}")
    if rep.plots_note:
        print(f"plots:   {rep.plots_note}")
    print(f"done in {time.perf_counter() - t0:.0f} s")
    return [summary]


def reproduce(out_md: Path, *, results_dir: Path, agents: Sequence[str] | None = None,
              settings: Sequence[str] | None = None, start: str = "tower", episodes: int = 50, seed: int = 0,
              workers: int = 1, ray: str | None = None, video: int = 0, idle_seconds: float = 30.0,
              training: Sequence[tuple[str, Path]] = (), plans: Sequence[Path] = (), energy: bool = True,
              progress: bool = True, command: str | None = None, protocol: str = DEFAULT_PROTOCOL,
              ray_timeout: float = DEFAULT_RAY_TIMEOUT_S, seed_set: str = DEFAULT_SEED_SET,
              allow_mixed: bool = False) -> Path:
    """Run the full protocol (resuming what exists) and write ``out_md``; see the module docstring."""
    chosen_protocol = get_protocol(protocol)
    check_seed_set(seed_set)
    names = list(agents) if agents else list(installed_agents())
    chosen, skipped = [], []
    for name in names:
        ref = resolve_agent(name)  # unknown names are an error, not a skip
        reason = ref.availability()
        (skipped.append(f"`{name}`: {reason}") if reason else chosen.append(name))
    if not chosen:
        raise UnknownAgentError("no agent can run here: " + "; ".join(skipped))
    setting_names = list(settings) if settings else list(STANDARD_SETTINGS)
    for s in setting_names:
        get_setting(s)
    # Everything that could fail after the episodes is checked before the first one: the
    # outputs, the training and plans files, and every results file to resume.
    out_md = Path(out_md)
    files_dir = out_md.parent / f"{out_md.stem}_files"
    if out_md.is_dir():
        raise UsageError(f"--out {out_md} is a folder; --out names the Markdown file to write (e.g. docs/RESULTS.md)")
    check_out_dir(out_md.parent)
    check_out_dir(files_dir, "--out's files folder")
    check_out_dir(results_dir, "--results")
    if training:
        check_training(training)
    plan_records = load_plans(plans) if plans else []
    prepared = [prepare_run(RunOptions(
        agent=name, setting=s, start=start, episodes=episodes, seed=seed, out=results_dir, resume=True,
        workers=workers, ray=ray, ray_timeout=ray_timeout, video=video, progress=progress,
        protocol=chosen_protocol, seed_set=seed_set, allow_mixed=allow_mixed))
        for name in chosen for s in setting_names]
    if ray:
        check_ray_address(ray, ray_timeout)
    started = datetime.now(UTC)
    summaries: list[RunSummary] = []
    with open_energy(energy) as session:
        if session.available and idle_seconds > 0:
            print(f"measuring idle power for {idle_seconds:g} s (keep the machine quiet) ...", file=sys.stderr)
            session.measure_idle(idle_seconds)
        for prep in prepared:
            summaries.append(run_benchmark(prep, session))
    rep = write_report([s.path for s in summaries], files_dir, training=training, paper=True,
                       title="hanoi-bench results")
    parts = [
        "# hanoi-bench results",
        "",
        f"Generated by `{command or 'hanoi-bench reproduce'}` on {machine_description()}, "
        f"{started.isoformat(timespec='minutes')} to {datetime.now(UTC).isoformat(timespec='minutes')}. "
        f"{episodes} episodes per setting ({start} start, {seed_set} seeds "
        f"{prepared[0].specs[0].seed}..{prepared[0].specs[-1].seed}), "
        f"agents: {', '.join(f'`{n}`' for n in chosen)}. Evaluation {chosen_protocol.describe()} "
        f"(`--protocol {chosen_protocol.name}`). Energy: "
        + ("energy-meter." if session.available else f"not measured ({session.reason})."),
        "",
    ]
    if skipped:
        parts += ["Not run: " + "; ".join(skipped) + ".", ""]
    parts += rep.sections
    if training:
        parts.append("Training energy: " + ", ".join(f"{label} = `{p}`" for label, p in training) + "\n")
    if plans:
        from hanoi_env.benchmark.plans.grading import cost_table, evaluate, quality_table

        records = plan_records
        verdicts = evaluate(records)
        t3, t3_records = quality_table(verdicts, paper=True)
        parts.append(to_markdown(t3))
        (files_dir / "plans.tex").write_text(to_latex(t3, "tab:hanoi_bench_plans"))
        write_csv(t3_records, files_dir / "plans.csv")
        t4 = cost_table(records, paper=True)
        if t4 is not None:
            parts.append(to_markdown(t4[0]))
            (files_dir / "plan_cost.tex").write_text(to_latex(t4[0], "tab:hanoi_bench_plan_cost"))
            write_csv(t4[1], files_dir / "plan_cost.csv")
    rel = files_dir.name
    if rep.images:
        parts.append("**Plots**\n\n" + "\n\n".join(f"![{p.stem}]({rel}/{p.name})" for p in rep.images) + "\n")
    if rep.plots_note:
        parts.append(f"Plots: {rep.plots_note}\n")
    parts.append(f"LaTeX and CSV versions of every table: `{files_dir}`.\n")
    out_md.parent.mkdir(parents=True, exist_ok=True)
    out_md.write_text("\n".join(parts))
    print(f"wrote {out_md} and {files_dir}/", file=sys.stderr)
    return out_md
