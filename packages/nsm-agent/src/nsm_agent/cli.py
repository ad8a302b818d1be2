"""``nsm-agent`` command line.

    nsm-agent learn-domain --graph node_transitions.json --out DIR [--time-limit S] [--seed S]
                           [--verify-up-to N] [--verify-graphs FILE ...]
                           [--learn-from feasible|demonstrations] [--demonstrations K] [--bias B ...]
    nsm-agent plan --domain domain.pddl --problem problem.pddl [--planner auto] [--search S]
    nsm-agent ground --model DIR --state state.json [--goal goal.json] [--out problem.pddl]
    nsm-agent planners
    nsm-agent train --dataset DIR --out MODEL_DIR [--resume | --overwrite] [--seed S]
    nsm-agent run [--model MODEL_DIR] [--setting hanoi3] [--episodes N]   (needs hanoi-env)
    nsm-agent plan-queries --queries DIR --out plans.jsonl [--model MODEL_DIR]   (Table III's NSM column)

Errors are reported on one line (``nsm-agent: error: ...``): exit code 2 for bad input (an
option, a file that is not what it claims, an output path that cannot be written: checked
before any work starts), 1 when the work itself fails (no domain within the search limits,
no plan, a training or run that fails).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from nsm_agent.outputs import check_output_dir, check_output_file
from nsm_agent.symbolic import held_out
from nsm_agent.symbolic.graph import GraphFormatError
from nsm_agent.symbolic.grounding import GroundingError
from nsm_agent.symbolic.learned_domain import BIASES, SOURCES, LearnedDomain, learn_domain
from nsm_agent.symbolic.learner.search import LearnerConfig, NoModelError
from nsm_agent.symbolic.learner.solver import available_threads
from nsm_agent.symbolic.learner.verify import VerificationError
from nsm_agent.symbolic.pddl_io import PDDLError
from nsm_agent.symbolic.planners import PLANNERS, PlannerError, installed_planners, plan

# bad input: exit code 2 (ValueError covers the model's and the output paths' errors too)
INPUT_ERRORS = (GraphFormatError, PDDLError, GroundingError, FileNotFoundError, held_out.HeldOutError, ValueError)
# the work failed: exit code 1
FAILURES = (NoModelError, VerificationError, PlannerError)
# the output path each command writes, and whether it is a folder
OUTPUTS = {"learn-domain": True, "train": True, "run": True, "ground": False, "plan-queries": False}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit code 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="nsm-agent", description="Neuro-symbolic agent: learn a PDDL domain, ground it, plan.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    learn = sub.add_parser("learn-domain", help="learn a PDDL domain from a node-transition file")
    learn.add_argument("--graph", required=True, type=_path, help="node_transitions.json")
    learn.add_argument("--out", required=True, type=_path, help="output directory")
    learn.add_argument("--time-limit", type=float, default=600.0, help="seconds for the whole search (default 600)")
    learn.add_argument("--attempt-time-limit", type=float, default=120.0, help="seconds per hyperparameter setting")
    learn.add_argument("--optimise-time", type=float, default=10.0, help="seconds to improve the first model")
    learn.add_argument("--threads", type=int, default=available_threads(), help="clingo threads (default: all cores)")
    learn.add_argument("--objects", choices=("observed", "abstract"), default="observed")
    learn.add_argument("--max-predicates", type=int, default=3)
    learn.add_argument("--max-action-arity", type=int, default=3)
    learn.add_argument("--seed", type=_non_negative, default=0, help="clingo's random seed (default 0)")
    learn.add_argument("--learn-from", choices=SOURCES, default="feasible",
                       help="feasible: the file's complete graphs (default); demonstrations: the "
                            "demonstrated edges alone, read open-world (feasible graphs held out)")
    learn.add_argument("--demonstrations", type=_positive, default=None,
                       help="with --learn-from demonstrations: the first K episodes only")
    learn.add_argument("--bias", choices=BIASES, nargs="+", default=(),
                       help="with --learn-from demonstrations: geometric (an atom's truth is a function of "
                            "its objects' observed contact relation), specific (most specific preconditions)")
    learn.add_argument("--verify-up-to", type=_positive, default=None, metavar="N",
                       help="also verify on a complete graph of every block count up to N "
                            "(from --verify-graphs, else written by `hanoi-env collect`)")
    learn.add_argument("--verify-graphs", type=_path, nargs="+", default=(), metavar="FILE",
                       help="node-transition files whose feasible graphs to verify on")

    p = sub.add_parser("plan", help="plan with a PDDL domain and problem, and validate the plan")
    p.add_argument("--domain", required=True, type=_path)
    p.add_argument("--problem", required=True, type=_path)
    p.add_argument("--planner", default="auto", choices=["auto", *PLANNERS])
    p.add_argument("--search", default=None, help="planner-specific search (see `nsm-agent planners`)")
    p.add_argument("--timeout", type=float, default=60.0)
    p.add_argument("--json", action="store_true", help="print the plan as JSON")

    g = sub.add_parser("ground", help="ground object poses into a PDDL problem with a learned domain")
    g.add_argument("--model", required=True, type=_path, help="directory written by learn-domain")
    g.add_argument("--state", required=True, type=_path, help='JSON {"objects": {name: {kind, position, half_size}}}')
    g.add_argument("--goal", type=_path, help="goal configuration, same format")
    g.add_argument("--out", type=_path, help="write the problem here (default: stdout)")

    sub.add_parser("planners", help="list the planners installed here and their searches")

    t = sub.add_parser("train", help="train a complete NSM model (domain, perception, skills) from an NSM collection")
    t.add_argument("--dataset", required=True, type=_path,
                   help="a hanoi-env NSM collection directory (preset nsm-50 or nsm-100)")
    t.add_argument("--out", required=True, type=_path, help="model directory to write")
    mode = t.add_mutually_exclusive_group()
    mode.add_argument("--resume", action="store_true", help="continue an interrupted training in --out")
    mode.add_argument("--overwrite", action="store_true", help="delete --out first")
    t.add_argument("--seed", type=_non_negative, default=0)
    t.add_argument("--iterations", type=_positive, default=None, help="diffusion training iterations per sub-step")
    t.add_argument("--planner", default="auto", choices=["auto", *PLANNERS])
    t.add_argument("--no-energy", action="store_true",
                   help="do not measure energy (by default the training runs under `energy-meter run` when installed)")
    t.add_argument("--no-bars", action="store_true", help="no progress bars")

    q = sub.add_parser("plan-queries", help="a PDDL plan per query of a `hanoi-bench plan-queries` folder, "
                                            "for `hanoi-bench plans`")
    q.add_argument("--queries", required=True, type=_path, help="query folder (its manifest.json)")
    q.add_argument("--out", required=True, type=_path, help="plans JSONL to write (replaced)")
    q.add_argument("--model", type=_path, default=None,
                   help="model directory (default: $NSM_AGENT_MODEL or the shipped one)")
    q.add_argument("--planner", default="auto", choices=["auto", *PLANNERS])
    q.add_argument("--search", default=None, help="planner-specific search (see `nsm-agent planners`)")
    q.add_argument("--timeout", type=float, default=60.0, help="seconds per plan (default 60)")
    q.add_argument("--name", default="nsm", help="the planner's name in the tables (default nsm)")

    r = sub.add_parser("run", help="quick check: run the NSM agent through hanoi-bench (needs hanoi-env)")
    r.add_argument("--model", type=_path, default=None,
                   help="model directory (default: $NSM_AGENT_MODEL or the shipped one)")
    r.add_argument("--setting", default="hanoi3", help="move, hanoi3, hanoi4, hanoi5 or a comma list (default hanoi3)")
    r.add_argument("--episodes", type=_positive, default=3)
    r.add_argument("--seed", type=_non_negative, default=0)
    r.add_argument("--out", type=_path, default=Path("results/nsm-agent-run"))
    r.add_argument("--video", type=_non_negative, default=0, help="record the first K episodes to MP4")
    existing = r.add_mutually_exclusive_group()
    existing.add_argument("--resume", action="store_true", help="continue the results already in --out")
    existing.add_argument("--overwrite", action="store_true",
                          help="replace the results in --out (kept until the new run's first episode)")
    return parser


def _int_at_least(minimum: int):
    """An argparse ``type``: integers >= ``minimum``, with a one-line error.

    The same wording as ``hanoi_env.argtypes.int_at_least``, which nsm-agent cannot import
    (it installs and runs without hanoi-env; tests/integration/test_package_boundaries.py).
    """

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {value}")
        return value

    return parse


def _path(text: str) -> Path:
    """An argparse ``type``: a non-empty path (``Path("")`` would silently be the current folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a path, got an empty string")
    return Path(text)


_positive = _int_at_least(1)
_non_negative = _int_at_least(0)


def _objects(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise FileNotFoundError(f"{path}: no such file") from exc
    except json.JSONDecodeError as exc:
        raise GroundingError(f"{path}: not JSON ({exc})") from exc
    objects = data.get("objects", data) if isinstance(data, dict) else None
    if not isinstance(objects, dict):
        raise GroundingError(f'{path}: expected {{"objects": {{name: {{kind, position, half_size}}}}}}')
    return objects


def _held_out(args: argparse.Namespace) -> list[held_out.HeldOutGraph]:
    """Held-out complete graphs: up to ``--verify-up-to`` blocks, else those of ``--verify-graphs``."""
    if args.verify_up_to is None:
        files = (g for f in args.verify_graphs for g in held_out.feasible_graphs(f))
        return list(held_out.largest_per_size(files).values())
    have = held_out.feasible_graphs(args.graph)
    return held_out.graphs_up_to(args.verify_up_to, have, args.verify_graphs, seed=args.seed)


def _learn(args: argparse.Namespace) -> int:
    if args.demonstrations is not None and args.learn_from != "demonstrations":
        raise ValueError("--demonstrations K needs --learn-from demonstrations")
    if args.bias and args.learn_from != "demonstrations":
        raise ValueError("--bias needs --learn-from demonstrations")
    config = LearnerConfig(
        max_predicates=args.max_predicates,
        max_action_arity=args.max_action_arity,
        objects=args.objects,
        attempt_time_limit=args.attempt_time_limit,
        optimise_time=args.optimise_time,
        threads=args.threads,
        seed=args.seed,
    )
    learned = learn_domain(args.graph, args.out, time_limit=args.time_limit, config=config,
                           source=args.learn_from, demonstrations=args.demonstrations, held_out=_held_out(args),
                           biases=args.bias)
    r = learned.report
    print(f"learned {learned.domain.summary()}")
    canonical = (f" (canonical among {r.equally_simple} equally simple)" if r.canonical
                 else " (not all equally simple domains enumerated)")
    print(f"on {r.training_graph} ({r.training_size[0]} nodes, {r.training_size[1]} edges)"
          f" in {r.timings['total_seconds']:.1f} s{canonical}")
    for m in r.meanings:
        print(f"  {m}")
    print(f"verified on {len(r.checks)} graphs")
    for c in r.held_out:
        verdict = "isomorphic" if c.isomorphic else f"NOT isomorphic ({c.reason})"
        print(f"held out: {c.name} ({c.blocks} blocks, {c.nodes} nodes, {c.edges} edges):"
              f" {verdict} in {c.seconds:.2f} s")
    print(f"wrote {', '.join(sorted(p.name for p in args.out.iterdir()))} to {args.out}")
    return 0


def _plan(args: argparse.Namespace) -> int:
    result = plan(args.domain, args.problem, planner=args.planner, search=args.search, timeout=args.timeout)
    if args.json:
        print(json.dumps({
            "planner": result.planner, "search": result.search, "optimal": result.optimal,
            "seconds": result.seconds, "validated": result.validated, "notes": list(result.notes),
            "steps": [[s.action, *s.args] for s in result.steps],
        }))
        return 0
    for step in result.steps:
        print(step)
    print(f"; {result.describe()}; validated by simulation", file=sys.stderr)
    for note in result.notes:
        print(f"; {note}", file=sys.stderr)
    return 0


def _ground(args: argparse.Namespace) -> int:
    learned = LearnedDomain.load(args.model)
    state = _objects(args.state)
    if args.goal is None:  # the state's facts, one per line
        text = "".join("(" + " ".join(fact) + ")\n" for fact in sorted(learned.ground_state(state)))
    else:
        text = learned.problem_from_poses(state, _objects(args.goal), name=args.state.stem)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
        print(f"wrote {args.out}", file=sys.stderr)
    else:
        print(text, end="")
    return 0


def _planners(_: argparse.Namespace) -> int:
    here = installed_planners()
    for name, cls in PLANNERS.items():
        planner = cls()
        status = "installed" if name in here else "not installed"
        searches = ", ".join(f"{s}{' (optimal)' if opt else ''}" for s, opt in planner.searches().items())
        print(f"{name}: {status}; searches: {searches}; default {planner.default_search}")
    return 0


def _energy_wrapped(args: argparse.Namespace, argv: Sequence[str]) -> int | None:
    """Re-run this training under ``energy-meter run`` when it is installed (None: it is not)."""
    import os
    import shutil
    import subprocess

    exe = Path(sys.executable).with_name("energy-meter")
    meter = str(exe) if exe.exists() else shutil.which("energy-meter")
    if meter is None or args.no_energy or os.environ.get("NSM_AGENT_TRAIN_CHILD"):
        return None
    session = 1
    manifest = args.out / "manifest.json"
    if args.resume and manifest.is_file():
        session = int(json.loads(manifest.read_text()).get("sessions", 1)) + 1
    name = "training_energy.json" if session == 1 else f"training_energy.session{session}.json"
    energy_file = Path(os.environ.get("TMPDIR", "/tmp")) / f"nsm-train-energy-{os.getpid()}.json"
    cmd = [meter, "run", "-o", str(energy_file), "--", sys.executable, "-m", "nsm_agent.cli", *argv]
    print(f"measuring energy: {' '.join(cmd[:4])} -- ...", file=sys.stderr)
    rc = subprocess.call(cmd, env={**os.environ, "NSM_AGENT_TRAIN_CHILD": "1"})
    if energy_file.exists() and (args.out / "manifest.json").is_file():
        from nsm_agent.training import record_energy_file

        shutil.move(str(energy_file), args.out / name)
        record_energy_file(args.out, name)
        print(f"energy: {args.out / name}", file=sys.stderr)
    return rc


def _train(args: argparse.Namespace, argv: Sequence[str] = ()) -> int:
    from dataclasses import replace

    from nsm_agent.training import TrainConfig, train

    wrapped = _energy_wrapped(args, argv)
    if wrapped is not None:
        return wrapped

    config = TrainConfig(seed=args.seed, planner=args.planner)
    if args.iterations is not None:
        config = replace(config, skills=replace(config.skills, iterations=args.iterations))
    t0 = time.perf_counter()
    manifest = train(args.dataset, args.out, config, resume=args.resume, overwrite=args.overwrite,
                     progress=not args.no_bars)
    stages = ", ".join(f"{k} {v['seconds']:.0f} s" for k, v in manifest["stages"].items())
    print(f"trained {args.out} in {time.perf_counter() - t0:.0f} s ({stages}); manifest: {args.out / 'manifest.json'}")
    return 0


def _run(args: argparse.Namespace) -> int:
    """Episodes through hanoi-bench, in a subprocess: nsm-agent never imports hanoi-env."""
    import shutil
    import subprocess

    from nsm_agent.model import read_manifest, resolve_model_dir

    exe = Path(sys.executable).with_name("hanoi-bench")
    bench = str(exe) if exe.exists() else shutil.which("hanoi-bench")
    if bench is None:
        raise RunError("`nsm-agent run` needs hanoi-env, which provides the environment and hanoi-bench: "
                       "pip install hanoi-env (nsm-agent alone learns domains, grounds and plans)")
    model = resolve_model_dir(args.model).resolve()
    read_manifest(model)  # a clear error now rather than from inside the harness
    cmd = [bench, "run", "--agent", "nsm", "--agent-opt", f"model={json.dumps(str(model))}",
           "--setting", args.setting, "--episodes", str(args.episodes), "--seed", str(args.seed),
           "--out", str(args.out), "--no-energy", "--idle-seconds", "0"]
    # existing results are replaced or continued only when asked (hanoi-bench refuses otherwise)
    cmd += ["--resume"] if args.resume else ["--overwrite"] if args.overwrite else []
    if args.video:
        cmd += ["--video", str(args.video)]
    print("+ " + " ".join(cmd), file=sys.stderr)
    return subprocess.call(cmd)


def _plan_queries(args: argparse.Namespace) -> int:
    from nsm_agent.plan_queries import plan_query_set

    n = plan_query_set(args.queries, args.out, model=args.model, planner=args.planner, search=args.search,
                       timeout=args.timeout, name=args.name)
    print(f"{args.out}: {n} PDDL plans; classify: hanoi-bench plans {args.out}", file=sys.stderr)
    return 0


class RunError(RuntimeError):
    """``nsm-agent run`` cannot start (hanoi-env missing)."""


def main(argv: Sequence[str] | None = None) -> int:
    from nsm_agent.model import ModelError
    from nsm_agent.training import TrainingError

    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)
    handlers = {"learn-domain": _learn, "plan": _plan, "ground": _ground, "planners": _planners,
                "train": _train, "run": _run, "plan-queries": _plan_queries}
    try:
        if args.command in OUTPUTS:
            check = check_output_dir if OUTPUTS[args.command] else check_output_file
            if args.out is not None:
                check(args.out)
        if args.command == "train":
            return _train(args, argv)
        return handlers[args.command](args)
    except (*FAILURES, RunError) as exc:
        return _report(exc, 1)
    except (*INPUT_ERRORS, ModelError, TrainingError) as exc:  # TrainingError: the dataset or --out
        return _report(exc, 2)
    except OSError as exc:  # a path that went bad while the command ran (disk full, removed)
        return _report(exc, 1)


def _report(exc: BaseException, code: int) -> int:
    """The error on one line (a learner's multi-line report indented below it); returns ``code``."""
    message = str(exc).splitlines()
    print(f"nsm-agent: error: {message[0] if message else type(exc).__name__}", file=sys.stderr)
    for line in message[1:]:
        print(f"  {line}", file=sys.stderr)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
