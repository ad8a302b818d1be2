"""Validate a plan by simulating it on the parsed domain and problem.

Supports the STRIPS subset planners read: conjunctions of atoms, negated atoms and
(in)equalities in preconditions and goals; added and deleted atoms in effects.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from pddl.logic.base import And, Not
from pddl.logic.predicates import EqualTo, Predicate

from nsm_agent.symbolic.domain import Fact, fact_str
from nsm_agent.symbolic.pddl_io import PDDLError, parse_domain, parse_problem
from nsm_agent.symbolic.planners.base import InvalidPlanError, PlanStep

Literal = tuple[bool, str, tuple[str, ...]]  # (positive, predicate or "=", terms)


def _conjuncts(formula) -> list:
    if formula is None:
        return []
    if isinstance(formula, And):
        return [x for op in formula.operands for x in _conjuncts(op)]
    return [formula]


def _literal(formula, where: str) -> Literal:
    positive = True
    if isinstance(formula, Not):
        positive, formula = False, formula.argument
    if isinstance(formula, Predicate):
        return positive, str(formula.name).lower(), tuple(str(t.name).lower() for t in formula.terms)
    if isinstance(formula, EqualTo):
        return positive, "=", (str(formula.left.name).lower(), str(formula.right.name).lower())
    raise PDDLError(f"{where}: unsupported construct {formula} (plain STRIPS only)")


@dataclass(frozen=True)
class GroundableAction:
    name: str
    params: tuple[str, ...]
    pre: tuple[Literal, ...]
    effects: tuple[Literal, ...]

    def bind(self, args: Sequence[str]) -> Mapping[str, str]:
        if len(args) != len(self.params):
            raise InvalidPlanError(f"{self.name} takes {len(self.params)} arguments, got {len(args)}")
        return dict(zip(self.params, args, strict=True))


def _ground(lit: Literal, binding: Mapping[str, str]) -> Literal:
    return lit[0], lit[1], tuple(binding.get(t, t) for t in lit[2])


def _holds(lit: Literal, state: set[Fact]) -> bool:
    positive, pred, terms = lit
    value = (terms[0] == terms[1]) if pred == "=" else ((pred, *terms) in state)
    return value == positive


class Simulator:
    """A parsed domain and problem, ready to replay plans."""

    def __init__(self, domain_source, problem_source):
        domain = parse_domain(domain_source)
        problem = parse_problem(problem_source)
        self.actions: dict[str, GroundableAction] = {}
        for a in domain.actions:
            where = f"action {a.name}"
            pre = tuple(_literal(x, where) for x in _conjuncts(a.precondition))
            eff = tuple(_literal(x, where) for x in _conjuncts(a.effect))
            if any(lit[1] == "=" for lit in eff):
                raise PDDLError(f"{where}: an effect cannot be an equality")
            self.actions[str(a.name).lower()] = GroundableAction(
                str(a.name).lower(), tuple(str(v.name).lower() for v in a.parameters), pre, eff
            )
        self.objects = {str(o.name).lower() for o in problem.objects} | {
            str(c.name).lower() for c in domain.constants
        }
        self.init: set[Fact] = set()
        for f in problem.init:
            positive, pred, terms = _literal(f, "init")
            if not positive or pred == "=":
                raise PDDLError(f"init: unsupported fact {f}")
            self.init.add((pred, *terms))
        self.goal = tuple(_literal(x, "goal") for x in _conjuncts(problem.goal))
        _check_names(domain, problem, self)

    def run(self, steps: Iterable[PlanStep]) -> set[Fact]:
        """The final state (raises :class:`InvalidPlanError` at the first bad step)."""
        state = set(self.init)
        for k, step in enumerate(steps):
            action = self.actions.get(step.action.lower())
            if action is None:
                raise InvalidPlanError(f"step {k} {step}: the domain has no action {step.action!r}")
            unknown = [a for a in step.args if a.lower() not in self.objects]
            if unknown:
                raise InvalidPlanError(f"step {k} {step}: unknown objects {unknown}")
            binding = action.bind([a.lower() for a in step.args])
            failed = [lit for lit in action.pre if not _holds(_ground(lit, binding), state)]
            if failed:
                shown = ", ".join(_show(_ground(lit, binding)) for lit in failed)
                raise InvalidPlanError(f"step {k} {step} is not applicable: {shown} does not hold")
            ground = [_ground(lit, binding) for lit in action.effects]
            state -= {(p, *t) for pos, p, t in ground if not pos}
            state |= {(p, *t) for pos, p, t in ground if pos}
        return state

    def validate(self, steps: Sequence[PlanStep]) -> None:
        """Raise :class:`InvalidPlanError` unless ``steps`` reach the goal."""
        final = self.run(steps)
        missing = [lit for lit in self.goal if not _holds(lit, final)]
        if missing:
            raise InvalidPlanError(
                f"the plan of {len(steps)} steps ends without the goal: {', '.join(_show(x) for x in missing)}"
            )


def _check_names(domain, problem, sim: Simulator) -> None:
    """What planners report unclearly or not at all, as :class:`PDDLError`: a problem for
    another domain, an undeclared predicate or one used with the wrong number of arguments,
    an undeclared object (pyperplan takes it for an unsolvable problem; Fast Downward's
    translator says only that it stopped)."""
    domain_name, wanted = str(domain.name).lower(), str(problem.domain_name).lower()
    if wanted != domain_name:
        raise PDDLError(f"the problem is for domain {wanted!r}, the domain is {domain_name!r}")
    arity = {str(p.name).lower(): p.arity for p in domain.predicates}

    def check(where: str, lit: Literal, objects: set[str] | None) -> None:
        _, pred, terms = lit
        if pred == "=":
            return
        if pred not in arity:
            raise PDDLError(f"{where}: predicate {pred!r} is not declared in the domain (it declares "
                            f"{', '.join(sorted(arity)) or 'none'})")
        if len(terms) != arity[pred]:
            raise PDDLError(
                f"{where}: ({pred} {' '.join(terms)}) has {len(terms)} arguments; {pred} takes {arity[pred]}"
            )
        unknown = [t for t in terms if objects is not None and t not in objects]
        if unknown:
            raise PDDLError(f"{where}: ({pred} {' '.join(terms)}) uses undeclared object {unknown[0]!r} "
                            f"(objects: {', '.join(sorted(objects)) or 'none'})")

    for action in sim.actions.values():
        for lit in (*action.pre, *action.effects):
            check(f"action {action.name}", lit, None)
    for fact in sorted(sim.init):
        check("init", (True, fact[0], tuple(fact[1:])), sim.objects)
    for lit in sim.goal:
        check("goal", lit, sim.objects)


def _show(lit: Literal) -> str:
    text = fact_str((lit[1], *lit[2]))
    return text if lit[0] else f"(not {text})"


def validate_plan(domain_source, problem_source, steps: Sequence[PlanStep]) -> None:
    """Simulate ``steps`` on the domain and problem (PDDL text or paths)."""
    Simulator(domain_source, problem_source).validate(steps)
