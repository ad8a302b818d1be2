"""PDDL text for learned domains and their problems, and parsing PDDL back.

The domain is plain ``:strips``: positive preconditions, add and delete effects, no
types, no equality. An action's inequality constraints become the static predicate
``(distinct ?a ?b)``, whose facts :func:`problem_to_pddl` writes into every problem's
init, because pyperplan supports neither ``=`` nor negative preconditions. Metric-FF,
Fast Downward and pyperplan all read this subset.
"""

from __future__ import annotations

import contextlib
import itertools
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

from nsm_agent.symbolic.domain import Atom, Domain, Fact, fact_str

DISTINCT = "distinct"


class PDDLError(ValueError):
    """Malformed or unsupported PDDL."""


def _vars(n: int) -> list[str]:
    return [f"?x{i}" for i in range(1, n + 1)]


def _atom(atom: Atom) -> str:
    return "(" + " ".join([atom.predicate, *(f"?x{i}" for i in atom.args)]) + ")"


def domain_to_pddl(domain: Domain, comment: str = "") -> str:
    """The domain as PDDL text (``comment`` lines go on top as ``;`` comments)."""
    lines = [f"; {line}" if line else ";" for line in comment.splitlines()]
    lines.append(f"(define (domain {domain.name})")
    lines.append("  (:requirements :strips)")
    preds = [
        "(" + " ".join([p.name, *_vars(p.arity)]) + ")" for p in domain.predicates
    ]
    if domain.uses_distinct:
        preds.append(f"({DISTINCT} ?x1 ?x2)")
    lines.append("  (:predicates " + " ".join(preds) + ")")
    for a in domain.actions:
        pre = [_atom(x) for x in a.pre] + [f"({DISTINCT} ?x{i} ?x{j})" for i, j in a.distinct]
        eff = [_atom(x) for x in a.add] + [f"(not {_atom(x)})" for x in a.delete]
        lines.append(f"  (:action {a.name}")
        lines.append(f"    :parameters ({' '.join(_vars(a.arity))})")
        lines.append(f"    :precondition (and {' '.join(pre)})")
        lines.append(f"    :effect (and {' '.join(eff)}))")
    lines.append(")")
    return "\n".join(lines) + "\n"


def distinct_facts(domain: Domain, objects: Sequence[str]) -> set[Fact]:
    """The ``distinct`` facts a problem over ``objects`` needs (none if unused)."""
    if not domain.uses_distinct:
        return set()
    return {(DISTINCT, a, b) for a, b in itertools.permutations(objects, 2)}


def problem_to_pddl(
    domain: Domain,
    objects: Sequence[str],
    init: Iterable[Fact],
    goal: Iterable[Fact],
    name: str = "task",
) -> str:
    """A problem over ``objects``; ``distinct`` facts are added to ``init`` as needed."""
    known = set(objects)
    init = set(init) | distinct_facts(domain, objects)
    goal = sorted(set(goal))
    if not goal:
        raise PDDLError("the goal is empty")
    preds = {p.name: p.arity for p in domain.predicates} | {DISTINCT: 2}
    for f in [*init, *goal]:
        if f[0] not in preds or len(f) - 1 != preds[f[0]]:
            raise PDDLError(f"{fact_str(f)} does not match a predicate of domain {domain.name}")
        unknown = [o for o in f[1:] if o not in known]
        if unknown:
            raise PDDLError(f"{fact_str(f)} names objects {unknown} that are not in the problem")
    lines = [
        f"(define (problem {name})",
        f"  (:domain {domain.name})",
        "  (:objects " + " ".join(objects) + ")",
        "  (:init " + " ".join(fact_str(f) for f in sorted(init)) + ")",
        "  (:goal (and " + " ".join(fact_str(f) for f in goal) + "))",
        ")",
    ]
    return "\n".join(lines) + "\n"


def pddl_text(source: str | Path) -> str:
    """PDDL given as text (it contains ``(``) or as a path to a file."""
    if isinstance(source, str) and "(" in source:
        return source
    if str(source).strip() == "":
        raise PDDLError("empty PDDL file path")
    path = Path(source)
    if path.is_dir():
        raise PDDLError(f"{path} is a folder, not a PDDL file")
    try:
        return path.read_text()
    except UnicodeDecodeError as exc:
        raise PDDLError(f"{path} is not a text file (PDDL is text): {exc.reason} at byte {exc.start}") from exc
    except OSError as exc:
        raise PDDLError(f"cannot read PDDL file {path}: {exc.strerror}") from exc


def _strip_comments(text: str) -> str:
    return "\n".join(line.split(";", 1)[0] for line in text.splitlines())


@contextlib.contextmanager
def _keep_tracebacklimit():
    """Restore ``sys.tracebacklimit`` after the ``pddl`` parser ran.

    pddl 0.4's parser sets it to 0 while parsing and, when the text is malformed, leaves it
    at 0: every traceback the process formats afterwards is empty (the harness then recorded
    agent errors without their stack).
    """
    had, old = hasattr(sys, "tracebacklimit"), getattr(sys, "tracebacklimit", None)
    try:
        yield
    finally:
        if had:
            sys.tracebacklimit = old
        elif hasattr(sys, "tracebacklimit"):
            del sys.tracebacklimit


def parse_domain(source: str | Path):
    """Parse a PDDL domain with the ``pddl`` library (raises :class:`PDDLError`)."""
    from pddl.parser.domain import DomainParser

    try:
        with _keep_tracebacklimit():
            return DomainParser()(_strip_comments(pddl_text(source)))
    except PDDLError:
        raise
    except Exception as exc:  # lark and pddl raise many types
        raise PDDLError(f"malformed PDDL domain: {_first_line(exc)}") from exc


def parse_problem(source: str | Path):
    """Parse a PDDL problem with the ``pddl`` library (raises :class:`PDDLError`)."""
    from pddl.parser.problem import ProblemParser

    try:
        with _keep_tracebacklimit():
            return ProblemParser()(_strip_comments(pddl_text(source)))
    except PDDLError:
        raise
    except Exception as exc:
        raise PDDLError(f"malformed PDDL problem: {_first_line(exc)}") from exc


def _first_line(exc: Exception) -> str:
    text = str(exc).strip() or type(exc).__name__
    return " ".join(text.splitlines()[:3])
