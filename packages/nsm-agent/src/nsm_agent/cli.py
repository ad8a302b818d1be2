"""``nsm-agent`` command line.

    nsm-agent learn-domain --graph node_transitions.json --out DIR [--time-limit S]
    nsm-agent plan --domain domain.pddl --problem problem.pddl [--planner auto] [--search S]
    nsm-agent ground --model DIR --state state.json [--goal goal.json] [--out problem.pddl]
    nsm-agent planners

Errors are reported on one line (``nsm-agent: error: ...``) with exit code 1.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from nsm_agent.symbolic.graph import GraphFormatError
from nsm_agent.symbolic.grounding import GroundingError
from nsm_agent.symbolic.learned_domain import LearnedDomain, learn_domain
from nsm_agent.symbolic.learner.search import LearnerConfig, NoModelError
from nsm_agent.symbolic.learner.solver import available_threads
from nsm_agent.symbolic.learner.verify import VerificationError
from nsm_agent.symbolic.pddl_io import PDDLError
from nsm_agent.symbolic.planners import PLANNERS, PlannerError, installed_planners, plan

ERRORS = (GraphFormatError, NoModelError, VerificationError, PDDLError, PlannerError, GroundingError, FileNotFoundError)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="nsm-agent", description="Neuro-symbolic agent: learn a PDDL domain, ground it, plan.")
    sub = parser.add_subparsers(dest="command", required=True)

    learn = sub.add_parser("learn-domain", help="learn a PDDL domain from a node-transition file")
    learn.add_argument("--graph", required=True, type=Path, help="node_transitions.json")
    learn.add_argument("--out", required=True, type=Path, help="output directory")
    learn.add_argument("--time-limit", type=float, default=600.0, help="seconds for the whole search (default 600)")
    learn.add_argument("--attempt-time-limit", type=float, default=120.0, help="seconds per hyperparameter setting")
    learn.add_argument("--optimise-time", type=float, default=10.0, help="seconds to improve the first model")
    learn.add_argument("--threads", type=int, default=available_threads(), help="clingo threads (default: all cores)")
    learn.add_argument("--objects", choices=("observed", "abstract"), default="observed")
    learn.add_argument("--max-predicates", type=int, default=3)
    learn.add_argument("--max-action-arity", type=int, default=3)

    p = sub.add_parser("plan", help="plan with a PDDL domain and problem, and validate the plan")
    p.add_argument("--domain", required=True, type=Path)
    p.add_argument("--problem", required=True, type=Path)
    p.add_argument("--planner", default="auto", choices=["auto", *PLANNERS])
    p.add_argument("--search", default=None, help="planner-specific search (see `nsm-agent planners`)")
    p.add_argument("--timeout", type=float, default=60.0)
    p.add_argument("--json", action="store_true", help="print the plan as JSON")

    g = sub.add_parser("ground", help="ground object poses into a PDDL problem with a learned domain")
    g.add_argument("--model", required=True, type=Path, help="directory written by learn-domain")
    g.add_argument("--state", required=True, type=Path, help='JSON {"objects": {name: {kind, position, half_size}}}')
    g.add_argument("--goal", type=Path, help="goal configuration, same format")
    g.add_argument("--out", type=Path, help="write the problem here (default: stdout)")

    sub.add_parser("planners", help="list the planners installed here and their searches")
    return parser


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


def _learn(args: argparse.Namespace) -> int:
    config = LearnerConfig(
        max_predicates=args.max_predicates,
        max_action_arity=args.max_action_arity,
        objects=args.objects,
        attempt_time_limit=args.attempt_time_limit,
        optimise_time=args.optimise_time,
        threads=args.threads,
    )
    learned = learn_domain(args.graph, args.out, time_limit=args.time_limit, config=config)
    r = learned.report
    print(f"learned {learned.domain.summary()}")
    print(f"on {r.training_graph} ({r.training_size[0]} nodes, {r.training_size[1]} edges) in {r.timings['total_seconds']:.1f} s")
    for m in r.meanings:
        print(f"  {m}")
    print(f"verified on {len(r.checks)} graphs; wrote {', '.join(sorted(p.name for p in args.out.iterdir()))} to {args.out}")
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
    if args.goal is None:
        for fact in sorted(learned.ground_state(state)):
            print("(" + " ".join(fact) + ")")
        return 0
    problem = learned.problem_from_poses(state, _objects(args.goal), name=args.state.stem)
    if args.out:
        args.out.write_text(problem)
    else:
        print(problem, end="")
    return 0


def _planners(_: argparse.Namespace) -> int:
    here = installed_planners()
    for name, cls in PLANNERS.items():
        planner = cls()
        status = "installed" if name in here else "not installed"
        searches = ", ".join(f"{s}{' (optimal)' if opt else ''}" for s, opt in planner.searches().items())
        print(f"{name}: {status}; searches: {searches}; default {planner.default_search}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    handlers = {"learn-domain": _learn, "plan": _plan, "ground": _ground, "planners": _planners}
    try:
        return handlers[args.command](args)
    except ERRORS as exc:
        message = str(exc).splitlines()
        print(f"nsm-agent: error: {message[0] if message else type(exc).__name__}", file=sys.stderr)
        for line in message[1:]:
            print(f"  {line}", file=sys.stderr)
        return 1
    except ValueError as exc:
        print(f"nsm-agent: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
