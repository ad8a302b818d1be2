"""``hanoi-bench``: run the paper's evaluation protocol on any installed agent.

Commands::

    hanoi-bench agents                          installed agents (entry points) and whether they can run
    hanoi-bench settings                        the settings and their episodes
    hanoi-bench run --agent NAME --setting S    N episodes (default 50) -> OUT/<agent>_<setting>.jsonl, OUT/summary.json
    hanoi-bench report RESULTS... --out DIR     Table II (+ Table I with --training), plots, summary.json
    hanoi-bench plan-queries --out DIR          image pairs + manifest for VLM planners (the paper's 50, or seeded)
    hanoi-bench plans PLANS.jsonl...            Table III (+ Table IV) of text plans
    hanoi-bench demo                            make demo: best agent, hanoi3, 3 episodes, a video, report
    hanoi-bench reproduce                       make reproduce: everything, 50 episodes -> docs/RESULTS.md

``run``, ``demo`` and ``reproduce`` take ``--protocol paper`` (the default: the paper's
runner, illegal moves do not end an episode, 7050-step cap, 3 of blocks 1-4 per episode in
the 3-block settings) or ``--protocol strict`` (an illegal move ends the episode, blocks
1..n); see :mod:`hanoi_env.benchmark.protocols`. The protocol is recorded in every
results file and named in every report.

Before the first episode (and the idle-power wait) every input is checked: each
setting's agent and results file (``--resume`` compatibility included), ``reproduce``'s
``--training`` and ``--plans`` files and outputs, a ``--ray`` address (``--ray-timeout``).
``run --resume`` with a larger ``--episodes`` extends a run; ``--episode-range A:B`` runs a
shard of the episode list (``report`` merges shards). ``--seed-set test`` (``run``,
``reproduce``) runs the reserved test seeds instead of the development ones; ``run
--label`` names a configuration of an agent (an ablation) and keeps its results apart;
``--resume --allow-mixed`` appends although the agent's code, model or configuration
changed (:mod:`hanoi_env.benchmark.run.provenance`). ``--no-bars`` hides the progress
bars (old name ``--no-progress``); ``--no-progress-limit`` is the 750-step rule.

Exit status: 0 on success; 1 when ``run`` ran episodes and every one of them (the new
episodes of this invocation, all settings together) ended in ``agent_error`` (the first
error's message is printed; the rows are kept); 2 on bad input (unknown agent, setting or
protocol, an agent that cannot be built, an ``--out`` that is an existing file, mismatched
results file on ``--resume`` (another protocol included), a results file of another
version or with a malformed row, a malformed plans file), 130 when interrupted (finished
episodes are kept; ``--resume`` continues).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hanoi_env.argtypes import float_at_least, int_at_least
from hanoi_env.benchmark.errors import BenchmarkError, UsageError

__all__ = ["main"]

EPILOG = """exit status:
  0    success
  1    `run` ran episodes and every new one ended in agent_error (the first error is printed)
  2    bad input (one line 'hanoi-bench: error: ...')
  130  interrupted (finished episodes are kept; --resume continues)"""


def _agent_options(items: Sequence[str]) -> dict[str, Any]:
    """``--agent-opt KEY=VALUE`` items as keyword arguments (KEY: identifiers joined by dots)."""
    opts: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not all(part.isidentifier() for part in key.split(".")):
            raise UsageError(f"--agent-opt expects KEY=VALUE with KEY a Python identifier or dotted identifiers "
                             f"(seed=1, recovery.max_recoveries=0), got {item!r}")
        try:
            opts[key] = json.loads(value)
        except json.JSONDecodeError:
            opts[key] = value
    return opts


def _settings(value: str) -> list[str]:
    from hanoi_env.benchmark.settings import SETTING_GROUPS, get_setting

    names: list[str] = []
    for v in (v.strip() for v in value.split(",")):
        for n in SETTING_GROUPS.get(v, (v,) if v else ()):
            get_setting(n)
            if n not in names:
                names.append(n)
    if not names:
        raise UsageError("--setting needs at least one setting name")
    return names


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text}")
    return v


def _add_protocol_option(p: argparse.ArgumentParser) -> None:
    from hanoi_env.benchmark.protocols import DEFAULT_PROTOCOL, PROTOCOLS

    p.add_argument("--protocol", choices=list(PROTOCOLS), default=DEFAULT_PROTOCOL,
                   help="evaluation protocol: paper (the paper's runner: illegal moves do not end an episode, "
                        "7050-step cap, a random 3 of blocks 1-4 in the 3-block settings) or strict (an illegal "
                        "move ends the episode, blocks 1..n); default %(default)s")


def _add_run_options(p: argparse.ArgumentParser) -> None:
    from hanoi_env.benchmark.settings import DEFAULT_SEED_SET, SEED_SETS

    _add_protocol_option(p)
    p.add_argument("--start", choices=["tower", "random"], default="tower",
                   help="initial configurations (default tower)")
    p.add_argument("--episodes", type=int_at_least(1, MAX_EPISODES, EPISODES_WHY), default=50,
                   help="episodes per setting (default 50)")
    p.add_argument("--seed", type=int_at_least(0), default=0, help="base seed: episode i uses seed+i (default 0)")
    p.add_argument("--seed-set", choices=list(SEED_SETS), default=DEFAULT_SEED_SET,
                   help="dev (default): the development seeds; test: the reserved block nobody tunes on "
                        f"(episode i uses {SEED_SETS['test']:,}+seed+i); recorded in the results and named in reports")
    p.add_argument("--workers", type=int_at_least(1), default=1,
                   help="local processes (default 1: this process); with more, durations include waiting for "
                        "shared cores and reports flag them")
    p.add_argument("--ray", metavar="ADDRESS", help="run on Ray: an address for ray.init (e.g. auto), or 'local'")
    p.add_argument("--ray-timeout", type=_positive_float, default=30.0, metavar="SECONDS",
                   help="give up connecting to --ray ADDRESS after this many seconds (default %(default)g)")
    p.add_argument("--video", type=int_at_least(0), default=0, metavar="K",
                   help="record the first K episodes per setting to MP4")
    p.add_argument("--no-energy", action="store_true", help="do not measure energy")
    p.add_argument("--idle-seconds", type=float_at_least(0), default=10.0,
                   help="idle baseline before the run, in seconds (default %(default)g; 0 skips)")
    _add_bars_option(p)


def _add_allow_mixed_option(p: argparse.ArgumentParser, prefix: str = "") -> None:
    p.add_argument("--allow-mixed", action="store_true",
                   help=f"{prefix}append to a results file even when the agent's code (commit), model digest or "
                        "configuration differs from the file's; each segment records its own, and reports say "
                        "which rows came from what")


def _add_bars_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-bars", "--no-progress", dest="no_bars", action="store_true",
                   help="no progress bars (--no-progress is the old name of this option; the 750-step "
                        "no-progress rule is --no-progress-limit)")


MAX_EPISODES = 100_000
EPISODES_WHY = ("every episode's start is drawn before the first one runs and each results header lists "
                "every seed: a million take minutes before anything happens; split larger runs")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hanoi-bench", description=__doc__.splitlines()[0], epilog=EPILOG,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    parser.set_defaults(_commands=sub.choices)  # main() reports a stray option with its command's usage

    sub.add_parser("agents", help="list installed agents").add_argument("--json", action="store_true")
    _add_protocol_option(sub.add_parser("settings", help="list the settings"))

    p = sub.add_parser("run", help="run an agent on settings", epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--agent", required=True, help="an installed agent name, or package.module:Class")
    p.add_argument("--agent-opt", action="append", default=[], metavar="KEY=VALUE",
                   help="keyword argument for the agent (VALUE parsed as JSON when it is JSON)")
    p.add_argument("--setting", required=True,
                   help="a setting (move, hanoi3 ... hanoi7, hanoi3-camera, ...), a group (standard: move to hanoi5; "
                        "large: hanoi6, hanoi7; robustness: the perturbed games; all), or a comma list")
    p.add_argument("--out", type=Path, default=Path("results"), help="results folder (default results/)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--resume", action="store_true",
                   help="continue existing results files (same options; a larger --episodes extends them)")
    g.add_argument("--overwrite", action="store_true", help="replace existing results files")
    _add_allow_mixed_option(p, "with --resume: ")
    p.add_argument("--label", help="a free-text label for this configuration of the agent (e.g. an ablation): "
                                   "recorded in the results, in the file name (OUT/<agent>-<label>_<setting>.jsonl) "
                                   "and in report rows, so differently labelled runs stay apart")
    p.add_argument("--camera-size", type=int_at_least(1), default=256,
                   help="camera images, pixels square (default 256)")
    p.add_argument("--max-steps", type=int_at_least(1), help="end an episode after this many steps (time_limit)")
    p.add_argument("--max-seconds", type=_positive_float,
                   help="end an episode after this many wall seconds (time_limit)")
    p.add_argument("--no-progress-limit", type=int_at_least(1), metavar="STEPS",
                   help="the no-progress rule: steps without a sub-task before an episode ends as no_progress "
                        "(default: the protocol's, 750; a deviation, recorded in the header; not about bars: "
                        "--no-bars)")
    p.add_argument("--episode-range", metavar="A:B",
                   help="run only episodes A to B-1 of the setting's --episodes list (a shard, e.g. one cluster "
                        "job each); writes OUT/<agent>_<setting>_epA-B.jsonl; `report` merges the shards")
    p.add_argument("--init-states", metavar="FILE|shipped",
                   help="start each episode from an init-state file's simulation state (hanoi-bench init-states; "
                        "'shipped': the file hanoi-env ships for each setting, test seeds), not from the seeded "
                        "reset alone: the same starts with any mujoco or robosuite; recorded in the header")
    _add_run_options(p)

    p = sub.add_parser("init-states", help="write a setting's episode starts as simulation states (LIBERO-style)",
                       description="Reset each episode of a setting as `run` does and write the settled "
                                   "simulation states; `run --init-states FILE` replays them exactly.")
    p.add_argument("--setting", required=True, help="move, hanoi3, hanoi4, hanoi5, hanoi6 or hanoi7")
    p.add_argument("--start", choices=["tower", "random"], default="tower")
    p.add_argument("--episodes", type=int_at_least(1, MAX_EPISODES, EPISODES_WHY), default=50)
    p.add_argument("--seed", type=int_at_least(0), default=0, help="base seed (as for run)")
    p.add_argument("--seed-set", choices=["dev", "test"], default="test")
    p.add_argument("--out", type=Path, required=True, help="the .npz file to write")
    _add_protocol_option(p)
    _add_bars_option(p)

    p = sub.add_parser("report", help="tables and plots from results files")
    p.add_argument("results", nargs="+", type=Path, help="results .jsonl files or folders")
    p.add_argument("--out", type=Path, default=Path("report"), help="output folder (default report/)")
    p.add_argument("--training", action="append", default=[], metavar="LABEL=FILE",
                   help="energy-meter JSON of a training run (Table I); repeatable")
    p.add_argument("--paper", action="store_true", help="add the paper's figures as comparison columns")
    p.add_argument("--plans", action="append", default=[], type=Path, metavar="PLANS.jsonl",
                   help="plans files to classify, for Tables III and IV (repeatable); a results folder's "
                        "plan files are not picked up without it")
    p.add_argument("--parse", choices=("strict", "lenient"), default="strict",
                   help="how --plans are read (see `hanoi-bench plans --help`; default strict)")
    p.add_argument("--no-plots", action="store_true")

    p = sub.add_parser("plans", help="classify text plans: optimal / suboptimal / invalid")
    p.add_argument("plans", nargs="+", type=Path, help="plans JSONL files (see hanoi_env.benchmark.plans.grading)")
    p.add_argument("--out", type=Path, help="also write md/tex/csv tables and plan_verdicts.jsonl here")
    p.add_argument("--paper", action="store_true", help="add the paper's figures as comparison columns")
    p.add_argument("--details", action="store_true", help="print one verdict per plan")
    p.add_argument("--parse", choices=("strict", "lenient"), default="strict",
                   help="strict: every line must be a command (the paper's reading, default); lenient: "
                        "skip a preamble, code fences and a closing sentence, read numbering and 'onto'")

    p = sub.add_parser("plan-queries", help="render a query set for VLM planners: initial and goal images + manifest",
                       description="Render pairs of agentview images (initial, goal) with their configurations, "
                                   "optimal plan lengths and seeds (docs/formats/plan_queries.md). --set paper: the "
                                   "paper's 50 queries (towers left -> right of blocks brg, bry, bgy, rgy and brgy, "
                                   "--pairs image pairs each); --set random: --queries seeded random starts of "
                                   "blocks 1..--n-blocks. A rerun renders only the missing images.")
    p.add_argument("--out", type=Path, required=True, help="query folder to write (manifest.json, images/)")
    p.add_argument("--set", dest="query_set", choices=("paper", "random"), default="paper",
                   help="paper (default) or random")
    p.add_argument("--pairs", type=int_at_least(1), default=None,
                   help="--set paper: image pairs per tower configuration (default 10: 50 queries)")
    p.add_argument("--n-blocks", type=int_at_least(1), default=None, help="--set random: blocks 1..N (default 4)")
    p.add_argument("--queries", type=int_at_least(1), default=None, help="--set random: number of queries (default 50)")
    p.add_argument("--goal", choices=("tower", "random"), default=None,
                   help="--set random: the tower on the right area (default) or a random configuration")
    p.add_argument("--seed", type=int_at_least(0), default=0, help="base seed: query q renders with seeds "
                   "seed+2q (initial) and seed+2q+1 (goal); random sets also draw their tasks from it (default 0)")
    p.add_argument("--camera-size", type=int_at_least(16), default=256, help="image side in pixels (default 256)")
    p.add_argument("--overwrite", action="store_true", help="replace a query set made with other options")
    _add_bars_option(p)

    p = sub.add_parser("demo", help="make demo: best available agent on hanoi3, with a video and the report")
    p.add_argument("--out", type=Path, default=Path("outputs/demo"), help="output folder (default %(default)s)")
    p.add_argument("--agent", help="agent to run (default: nsm if it can run here, else scripted)")
    p.add_argument("--setting", default="hanoi3", help="setting to run (default %(default)s)")
    p.add_argument("--episodes", type=int_at_least(1), default=3, help="episodes (default %(default)s)")
    p.add_argument("--video", type=int_at_least(0), default=1, metavar="K",
                   help="record the first K episodes to MP4 (default %(default)s)")
    p.add_argument("--seed", type=int_at_least(0), default=0, help="base seed: episode i uses seed+i (default 0)")
    p.add_argument("--idle-seconds", type=float_at_least(0), default=5.0,
                   help="idle baseline before the run, in seconds (default %(default)g; 0 skips)")
    p.add_argument("--no-energy", action="store_true", help="do not measure energy")
    _add_bars_option(p)
    _add_protocol_option(p)

    p = sub.add_parser("reproduce", help="make reproduce: every agent and setting, 50 episodes -> docs/RESULTS.md")
    p.add_argument("--out", type=Path, default=Path("docs/RESULTS.md"), help="report to write (default %(default)s)")
    p.add_argument("--results", type=Path,
                   help="results folder, resumed when it exists (default: results/ beside --out, so "
                        "docs/results for docs/RESULTS.md, as `make reproduce`)")
    p.add_argument("--agents", help="comma list (default: every installed agent that can run here)")
    p.add_argument("--setting", default="standard",
                   help="comma list, standard (move, hanoi3, hanoi4, hanoi5) or all (+ hanoi6, hanoi7); "
                        "default standard")
    p.add_argument("--training", action="append", default=[], metavar="LABEL=FILE",
                   help="energy-meter JSON of a training run, for Table I (repeatable)")
    p.add_argument("--plans", action="append", default=[], type=Path, metavar="PLANS.jsonl",
                   help="plans to classify, for Tables III/IV (repeatable)")
    _add_allow_mixed_option(p, "when resuming: ")
    _add_run_options(p)
    p.set_defaults(idle_seconds=30.0)
    return parser


def _cmd_agents(args) -> int:
    from hanoi_env.benchmark.agents import AgentRequirements, installed_agents

    rows = []
    for name, ia in installed_agents().items():
        ref = ia.ref()
        try:
            factory = ref.load_factory()
            req = AgentRequirements.of(factory)
            reason = ref.availability()
            status = "ready" if reason is None else f"unavailable: {reason}"
            rows.append({"name": name, "target": ia.target, "package": ia.distribution, **req.to_dict(),
                         "status": status, "note": ia.note})
        except BenchmarkError as err:
            rows.append({"name": name, "target": ia.target, "package": ia.distribution, "status": f"broken: {err}",
                         "note": ia.note})
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    if not rows:
        print("no agents installed")
    for r in rows:
        flags = [f for f, on in (("privileged", r.get("privileged")), ("planner-guided", r.get("planner_guided")))
                 if on]
        cams = ",".join(r.get("cameras", [])) or "no cameras"
        print(f"{r['name']:<12} {r['target']}  [{r['package'] or '?'}]  "
              f"{cams}{'; ' + ', '.join(flags) if flags else ''}  -> {r['status']}")
        if r.get("note"):
            print(f"{'':<12} note: {r['note']}")
    return 0


def _cmd_settings(args) -> int:
    from hanoi_env.benchmark.protocols import get_protocol
    from hanoi_env.benchmark.settings import PERTURBED_BASES, SETTINGS, episode_specs
    from hanoi_env.perturbations import KINDS

    protocol = get_protocol(args.protocol)
    for s in SETTINGS.values():
        if s.perturbation:
            continue
        spec = episode_specs(s, "tower", 1, protocol=protocol)[0]
        print(f"{s.name:<8} {s.title:<16} {s.n_blocks} blocks, task={s.task}; tower start, episode 0: "
              f"{spec.initial} -> {spec.goal} ({spec.optimal_moves} moves, {2 * spec.optimal_moves} sub-tasks)")
    kinds = ", ".join(k.replace("_", "-") for k in KINDS)
    print(f"{'/'.join(PERTURBED_BASES)}-KIND: the base's episodes under one perturbation at magnitude 1, KIND one of "
          f"{kinds} (hanoi_env.perturbations)")
    print("starts: tower (default) or random (--start random); episode i uses seed base+i")
    print(f"evaluation {protocol.describe()} (--protocol)")
    return 0


def _open_session(args):
    from hanoi_env.benchmark.run.energy import open_energy

    session = open_energy(not args.no_energy)
    if session.available and args.idle_seconds > 0:
        print(f"measuring idle power for {args.idle_seconds:g} s (keep the machine quiet) ...", file=sys.stderr)
        session.measure_idle(args.idle_seconds)
    elif not session.available:
        print(f"energy: {session.reason}", file=sys.stderr)
    return session


def _cmd_run(args) -> int:
    from hanoi_env.benchmark.report import load_groups, table2, write_summary
    from hanoi_env.benchmark.report.tables import to_markdown
    from hanoi_env.benchmark.run.session import (
        RunOptions,
        check_out_dir,
        parse_episode_range,
        prepare_run,
        run_benchmark,
    )

    settings = _settings(args.setting)
    check_out_dir(args.out)
    options = _agent_options(args.agent_opt)
    shard = parse_episode_range(args.episode_range) if args.episode_range else None
    # Every setting's agent, options and results file is checked before the idle wait and the first episode.
    prepared = [prepare_run(RunOptions(
        agent=args.agent, agent_options=options, setting=s, start=args.start, episodes=args.episodes,
        seed=args.seed, out=args.out, resume=args.resume, overwrite=args.overwrite, workers=args.workers,
        ray=args.ray, ray_timeout=args.ray_timeout, video=args.video, camera_size=args.camera_size,
        max_steps=args.max_steps, max_seconds=args.max_seconds, no_progress_limit=args.no_progress_limit,
        progress=not args.no_bars, protocol=args.protocol, episode_range=shard, seed_set=args.seed_set,
        label=args.label, allow_mixed=args.allow_mixed, init_states=args.init_states)) for s in settings]
    if args.ray:
        from hanoi_env.benchmark.run.parallel import check_ray_address

        check_ray_address(args.ray, args.ray_timeout)  # before the idle wait
    summaries = []
    with _open_session(args) as session:
        for prep in prepared:
            summaries.append(run_benchmark(prep, session))
    for s in summaries:
        ends = ", ".join(f"{t} {n}" for t, n in sorted(s.terminations.items())) or "none"
        print(f"{s.path}: {s.episodes} episodes ({s.new} new), {s.successes} successes; terminations: {ends}",
              file=sys.stderr)
        if s.first_error is not None:
            print(f"  first agent error: {s.first_error}", file=sys.stderr)
    groups = load_groups([s.path for s in summaries])
    table, _ = table2(groups)
    print(to_markdown(table))
    summary = write_summary(groups, args.out / "summary.json")
    print(f"summary: {summary} (this run's settings; `hanoi-bench report` writes one for any results)",
          file=sys.stderr)
    new = sum(s.new for s in summaries)
    if new and all(s.new_agent_errors == s.new for s in summaries):
        print(f"hanoi-bench: all {new} new episode(s) ended in agent_error; see the first error above "
              "(exit status 1)", file=sys.stderr)
        return 1
    return 0


def _cmd_report(args) -> int:
    from hanoi_env.benchmark.report import parse_training_args, write_report
    from hanoi_env.benchmark.run.session import check_out_dir

    check_out_dir(args.out)
    rep = write_report(args.results, args.out, training=parse_training_args(args.training), paper=args.paper,
                       plots=not args.no_plots, plans=args.plans, parse=args.parse)
    print(rep.table2_markdown)
    for note in rep.skipped:
        print(f"note: {note}", file=sys.stderr)
    print(f"wrote {len(rep.files)} files to {args.out}/ (report.md, table2.md/.tex/.csv, ...)", file=sys.stderr)
    if rep.plots_note:
        print(f"plots: {rep.plots_note}", file=sys.stderr)
    return 0


def _cmd_plans(args) -> int:
    from hanoi_env.benchmark.plans.grading import load_plans, plan_tables, write_plan_tables
    from hanoi_env.benchmark.report.tables import to_markdown
    from hanoi_env.benchmark.run.session import check_out_dir

    if args.out:
        check_out_dir(args.out)
    records = load_plans(args.plans)
    verdicts, t3, t4 = plan_tables(records, args.parse, args.paper)
    print(to_markdown(t3[0]))
    if t4 is not None:
        print(to_markdown(t4[0]))
    if args.details:
        for v in verdicts:
            if v["verdict"] in ("invalid", "unparseable"):
                why = f" ({v['reason']}{', line ' + str(v['line']) if v['line'] else ''})" if v["reason"] else ""
                print(f"{v['source']}: {v['planner']}: {v['verdict']}{why}; "
                      f"the optimal plan has {v['optimal_moves']} moves")
            else:
                print(f"{v['source']}: {v['planner']}: {v['verdict']}, {v['moves']} of {v['optimal_moves']} moves")
    if args.out:
        write_plan_tables(args.out, verdicts, t3, t4)
        print(f"wrote {args.out}/plans.md/.tex/.csv and plan_verdicts.jsonl", file=sys.stderr)
    return 0


def _cmd_plan_queries(args) -> int:
    from hanoi_env.benchmark.plans.queries import render_queries

    paper_only, random_only = {"--pairs": args.pairs}, {"--n-blocks": args.n_blocks, "--queries": args.queries,
                                                          "--goal": args.goal}
    wrong = [k for k, v in (random_only if args.query_set == "paper" else paper_only).items() if v is not None]
    if wrong:
        other = "random" if args.query_set == "paper" else "paper"
        raise UsageError(f"{', '.join(wrong)} only go with --set {other} (this is --set {args.query_set})")
    manifest, rendered = render_queries(
        args.out, args.query_set, pairs=args.pairs or 10, n_blocks=args.n_blocks or 4, queries=args.queries or 50,
        seed=args.seed, goal=args.goal or "tower", camera_size=args.camera_size, overwrite=args.overwrite,
        progress=not args.no_bars)
    n = len(json.loads(manifest.read_text())["queries"])
    print(f"{manifest}: {n} queries ({rendered} rendered now, {n - rendered} already there)", file=sys.stderr)
    return 0


def _cmd_demo(args) -> int:
    from hanoi_env.benchmark.workflows import demo

    demo(args.out, agent=args.agent, setting=args.setting, episodes=args.episodes, video=args.video,
         idle_seconds=args.idle_seconds, seed=args.seed, energy=not args.no_energy, progress=not args.no_bars,
         protocol=args.protocol)
    return 0


def _cmd_reproduce(args, argv: Sequence[str]) -> int:
    from hanoi_env.benchmark.report import parse_training_args
    from hanoi_env.benchmark.workflows import reproduce

    agents = [a.strip() for a in args.agents.split(",") if a.strip()] if args.agents else None
    results = args.results if args.results is not None else args.out.parent / "results"
    reproduce(args.out, results_dir=results, agents=agents, settings=_settings(args.setting), start=args.start,
              episodes=args.episodes, seed=args.seed, workers=args.workers, ray=args.ray, video=args.video,
              idle_seconds=args.idle_seconds, training=parse_training_args(args.training), plans=args.plans,
              energy=not args.no_energy, progress=not args.no_bars, protocol=args.protocol,
              ray_timeout=args.ray_timeout, seed_set=args.seed_set, allow_mixed=args.allow_mixed,
              command="hanoi-bench " + " ".join(shlex.quote(a) for a in argv))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args, stray = parser.parse_known_args(argv)
    if stray:  # argparse would print the top-level usage; the command's own says what it takes
        args._commands[args.command].error(f"unrecognized arguments: {' '.join(stray)}")
    from hanoi_env.benchmark.run.runner import quiet_robosuite

    quiet_robosuite()
    try:
        if args.command == "agents":
            return _cmd_agents(args)
        if args.command == "settings":
            return _cmd_settings(args)
        if args.command == "run":
            return _cmd_run(args)
        if args.command == "report":
            return _cmd_report(args)
        if args.command == "plans":
            return _cmd_plans(args)
        if args.command == "plan-queries":
            return _cmd_plan_queries(args)
        if args.command == "demo":
            return _cmd_demo(args)
        if args.command == "init-states":
            return _cmd_init_states(args)
        return _cmd_reproduce(args, argv)
    except BenchmarkError as err:
        print(f"hanoi-bench: error: {err}", file=sys.stderr)
        return err.exit_code
    except OSError as err:  # a path the user gave that cannot be written or read (read-only, full, ...)
        where = f"{err.filename}: " if err.filename else ""
        print(f"hanoi-bench: error: {where}{err.strerror or err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("hanoi-bench: interrupted; finished episodes are saved (continue with --resume)", file=sys.stderr)
        return 130


def _cmd_init_states(args: argparse.Namespace) -> int:
    from hanoi_env.benchmark.init_states import write_init_states
    from hanoi_env.benchmark.settings import get_setting

    get_setting(args.setting)  # an unknown name is a usage error before the simulator starts
    path = write_init_states(args.out, args.setting, args.start, args.episodes, args.seed, args.protocol,
                             args.seed_set, progress=not args.no_bars)
    print(f"wrote {path} ({args.episodes} episodes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
