"""Learning a domain from the demonstrations alone, verified on complete 3-, 4-, 5-block games.

For each K of ``--demonstrations`` (default 10 25 50): ``learn_domain(source=
"demonstrations", demonstrations=K)`` on the first K demonstrated episodes of the
node-transition file (open world: every demonstrated edge must be a ground action, an
undemonstrated one is "not seen"; simplest domain), with each of ``--variants`` of the
open-world biases (none; ``geometric``: an atom's truth is a function of its objects'
observed contact relation; ``geometric+specific``: and the most specific preconditions),
then verification on the complete
graphs: the file's largest (3 blocks) and 4- and 5-block graphs written by hanoi-env's
collector (``--verify-graphs FILE ...``, else ``hanoi-env collect`` is run as a
subprocess, about 30 s each). For comparison the same verification of the domain learned
from the file's complete graphs. Prints Markdown (``--write`` appends it to
docs/BENCHMARKS.md).

    python bench/learn_from_demonstrations.py [--graph FILE] [--demonstrations 10 25 50]
        [--variants none geometric geometric+specific] [--verify-graphs F4 F5] [--threads 2] [--write]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import tempfile
from pathlib import Path

from _benchmarks_md import append_to_benchmarks

from nsm_agent.symbolic import held_out
from nsm_agent.symbolic.learned_domain import LearnedDomain, learn_domain
from nsm_agent.symbolic.learner.search import LearnerConfig
from nsm_agent.symbolic.learner.solver import available_threads

ROOT = Path(__file__).resolve().parents[1]
DEFAULTS = (
    ROOT / "data" / "nsm-50" / "node_transitions.json",
    ROOT / "tests" / "fixtures" / "nsm-50" / "node_transitions.json",
)


def _cell(c) -> str:
    if c.isomorphic:
        return f"isomorphic ({c.nodes} nodes, {c.edges} edges; {c.seconds:.1f} s)"
    reached = (
        f"reaches {c.reachable_states} states, {c.reachable_edges} transitions"
        if c.reachable_states is not None
        else "reaches more than 20x the graph's states"
    )
    return f"**no**: {reached} from the grounded start (graph {c.nodes}, {c.edges}; {c.seconds:.1f} s)"


def _pddl_action(learned: LearnedDomain) -> str:
    body = learned.domain_pddl.split("(:action", 1)[1].rsplit(")", 1)[0]
    return " ".join(("(:action" + body).split())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--graph", type=Path, default=next((d for d in DEFAULTS if d.is_file()), DEFAULTS[0]))
    p.add_argument("--demonstrations", type=int, nargs="+", default=[10, 25, 50])
    p.add_argument("--variants", nargs="+", default=["none", "geometric", "geometric+specific"])
    p.add_argument("--verify-graphs", type=Path, nargs="*", default=[])
    p.add_argument("--threads", type=int, default=available_threads())
    p.add_argument("--write", action="store_true", help="append the result to docs/BENCHMARKS.md")
    args = p.parse_args()
    have = held_out.feasible_graphs(args.graph)
    extra = held_out.graphs_up_to(5, have, args.verify_graphs)
    config = LearnerConfig(threads=args.threads)
    lines = [
        "Command: `python bench/learn_from_demonstrations.py"
        f" --demonstrations {' '.join(map(str, args.demonstrations))}"
        f" --variants {' '.join(args.variants)}"
        f"{' --verify-graphs ...' if args.verify_graphs else ''} --threads {args.threads}`; "
        f"{datetime.date.today().isoformat()}; machine: {platform.machine()}, {os.cpu_count()} CPUs, "
        f"clingo threads {args.threads}, load average {os.getloadavg()[0]:.1f} at the start. "
        f"Graph file `{args.graph.relative_to(ROOT) if args.graph.is_relative_to(ROOT) else args.graph}`; "
        "4- and 5-block graphs: " + ", ".join(f"`{h.graph.name}` from {h.origin}" for h in extra) + ".",
        "",
        "| learned from | biases | training graph (nodes, edges) | learning s | learned action"
        " | 3 blocks | 4 blocks | 5 blocks |",
        "|---|---|---|---|---|---|---|---|",
    ]
    biases = {v: () if v == "none" else tuple(v.split("+")) for v in args.variants}
    runs = [("complete graphs (default)", None, "-")]
    runs += [(f"{k} demonstrations", k, v) for k in args.demonstrations for v in args.variants]
    details = []
    for label, k, variant in runs:
        with tempfile.TemporaryDirectory() as out:
            if k is None:
                learned = learn_domain(args.graph, out, config=config, held_out=extra)
                three = next(c for c in learned.report.checks if c.name.startswith("feasible/") and c.objects == 6)
                cells = {3: f"reproduced ({three.nodes} nodes, {three.edges} edges; trained on it)"}
            else:
                learned = learn_domain(args.graph, out, config=config, source="demonstrations", demonstrations=k,
                                       held_out=extra, biases=biases[variant])
                cells = {}
        r = learned.report
        cells.update({c.blocks: _cell(c) for c in r.held_out if c.blocks >= 3})
        learn_s = sum(v for key, v in r.timings.items() if key.startswith("learn_seconds"))
        lines.append(
            f"| {label} | {variant} | {r.training_size[0]}, {r.training_size[1]} | {learn_s:.1f}"
            f" | `{_pddl_action(learned)}` | "
            + " | ".join(cells.get(n, "-") for n in (3, 4, 5)) + " |"
        )
        print(lines[-1], flush=True)
        details.append(
            f"- {label}, {variant}: " + "; ".join(r.meanings)
            + f" ({r.equally_simple} equally simple, canonical: {r.canonical})"
        )
    text = "\n".join([*lines, "", "Meanings on the training graph:", "", *details]) + "\n"
    print(text)
    if args.write:
        append_to_benchmarks(text)


if __name__ == "__main__":
    main()
