"""Plan time and length for n = 3..10 blocks, every installed planner and search.

Learns the domain once (``nsm-agent learn-domain`` on ``--graph``, by default the real
``data/nsm-50/node_transitions.json`` when it exists, else a generated file in its
format; or loads ``--model``), grounds the standard n-block tower on the left area and
the goal tower on the right area from nominal poses (block i has half-size
0.02 + 0.0025 (i - 1) m: the environment's five sizes, extrapolated beyond 5), and plans
with ``nsm_agent.plan`` for each planner and search, and with the default (``auto``).
Times are end to end: the ``plan()`` call, including writing the files, the planner's
process, parsing and validating the plan. A configuration that times out is not tried
on larger n.

    python bench/planners.py [--graph FILE | --model DIR] [--max-blocks 10] [--timeout 60]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from learn_domain import default_graph

from nsm_agent.symbolic.learned_domain import LearnedDomain, learn_domain
from nsm_agent.symbolic.planners import PLANNERS, PlannerError, installed_planners, plan

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "nsm_agent"))
import nsm_hanoi_world as world  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--graph", type=Path, default=None)
    p.add_argument("--model", type=Path, default=None, help="a learn-domain output directory")
    p.add_argument("--min-blocks", type=int, default=3)
    p.add_argument("--max-blocks", type=int, default=10)
    p.add_argument("--timeout", type=float, default=60.0)
    p.add_argument("--repeat", type=int, default=1, help="runs per cell; the fastest is reported")
    args = p.parse_args()
    if args.model:
        learned, origin = LearnedDomain.load(args.model), f"model `{args.model}`"
    else:
        path, origin = (args.graph, f"`{args.graph}`") if args.graph else default_graph()
        with tempfile.TemporaryDirectory() as out:
            learned = learn_domain(path, out)
    configs = [("auto", None)]
    for name in installed_planners():
        configs += [(name, s) for s in PLANNERS[name]().searches()]
    print(f"Domain learned from {origin}: {learned.domain.summary()}; load average {os.getloadavg()[0]:.1f}\n")
    ns = list(range(args.min_blocks, args.max_blocks + 1))
    header = "| planner | search | " + " | ".join(f"n={n}" for n in ns) + " |"
    print(header + "\n|" + "---|" * (len(ns) + 2))
    for planner, search in configs:
        cells, given_up = [], False
        for n in ns:
            if given_up:
                cells.append("-")
                continue
            problem = learned.problem_from_poses(world.tower_objects(n, 0), world.tower_objects(n, 2), name=f"tower{n}")
            best = None
            for _ in range(args.repeat):
                start = time.monotonic()
                try:
                    result = plan(learned.domain_pddl, problem, planner=planner, search=search, timeout=args.timeout)
                except PlannerError as exc:
                    cells.append(f"{type(exc).__name__.removesuffix('Error')}")
                    given_up = True
                    break
                seconds = time.monotonic() - start
                best = min(best or (seconds, result), (seconds, result), key=lambda x: x[0])
            if best is not None:
                seconds, result = best
                optimal = "" if result.optimal else "*"
                via = f" ({result.search})" if planner == "auto" else ""
                cells.append(f"{seconds:.2f} s, {len(result)}{optimal}{via}")
        print(f"| {planner} | {search or 'default'} | " + " | ".join(cells) + " |")
    print("\nCells: end-to-end seconds, plan length (* = satisficing search, no optimality guarantee).")


if __name__ == "__main__":
    main()
