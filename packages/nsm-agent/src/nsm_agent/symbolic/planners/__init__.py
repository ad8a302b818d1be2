"""Planners behind one interface, and :func:`plan`, which picks, runs and validates.

``plan(domain, problem, planner="auto", search=None, timeout=60)`` returns a validated
:class:`Plan` or raises a typed error (:class:`UnsolvableProblemError`,
:class:`PlannerTimeoutError`, :class:`~nsm_agent.symbolic.pddl_io.PDDLError`,
:class:`PlannerNotFoundError`, :class:`PlannerFailedError`, :class:`InvalidPlanError`).

``planner="auto"`` takes the best installed planner (Fast Downward, else pyperplan) and
picks the search by the problem: optimal blind search (Fast Downward's A* with the blind
heuristic, pyperplan's breadth-first search), which is the fastest way to a shortest plan
where the state space is small, for a share of the time; if that share runs out the
state space is large, and a satisficing search (lama-first, greedy best-first with hFF)
gets the rest. The plan says which planner and search produced it.
"""

from __future__ import annotations

import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from nsm_agent.symbolic.pddl_io import PDDLError, pddl_text
from nsm_agent.symbolic.planners.base import (
    InvalidPlanError,
    Plan,
    Planner,
    PlannerError,
    PlannerFailedError,
    PlannerNotFoundError,
    PlannerTimeoutError,
    PlanResult,
    PlanStep,
    Timeout,
    Unsolvable,
    UnsolvableProblemError,
)
from nsm_agent.symbolic.planners.fast_downward import FastDownward
from nsm_agent.symbolic.planners.metric_ff import MetricFF
from nsm_agent.symbolic.planners.pyperplan_planner import Pyperplan
from nsm_agent.symbolic.planners.validate import Simulator, validate_plan

__all__ = [
    "PLANNERS",
    "InvalidPlanError",
    "Plan",
    "PlanStep",
    "Planner",
    "PlannerError",
    "PlannerFailedError",
    "PlannerNotFoundError",
    "PlannerTimeoutError",
    "Timeout",
    "Unsolvable",
    "UnsolvableProblemError",
    "get_planner",
    "installed_planners",
    "plan",
    "validate_plan",
]

PLANNERS: dict[str, type[Planner]] = {
    "fast-downward": FastDownward,
    "pyperplan": Pyperplan,
    "metric-ff": MetricFF,
}
# auto: (planner, optimal search for small state spaces, satisficing search for large ones)
AUTO_ORDER = (("fast-downward", "blind", "lama-first"), ("pyperplan", "bfs", "gbf-hff"))
OPTIMAL_SHARE = 0.5  # of the timeout, at most OPTIMAL_BUDGET seconds
OPTIMAL_BUDGET = 20.0


def get_planner(name: str) -> Planner:
    """An installed planner by name (raises :class:`PlannerNotFoundError`)."""
    if name not in PLANNERS:
        raise PlannerNotFoundError(f"unknown planner {name!r}; choose one of {['auto', *PLANNERS]}")
    planner = PLANNERS[name]()
    if not planner.available():
        if isinstance(planner, MetricFF):
            planner.binary()  # raises with instructions
        if isinstance(planner, FastDownward):
            raise PlannerNotFoundError(
                "Fast Downward is not installed: pip install 'nsm-agent[fast-downward]'"
            )
        raise PlannerNotFoundError(f"{name} is not installed")
    return planner


def installed_planners() -> list[str]:
    """Names of the planners that can run here."""
    return [name for name, cls in PLANNERS.items() if cls().available()]


def plan(
    domain: str | Path,
    problem: str | Path,
    planner: str = "auto",
    search: str | None = None,
    timeout: float = 60.0,
) -> Plan:
    """Plan for ``problem`` in ``domain`` (PDDL text or paths) and validate the plan."""
    if timeout <= 0:
        raise ValueError(f"timeout must be positive, got {timeout}")
    domain_text, problem_text = pddl_text(domain), pddl_text(problem)
    # Parse (for validation) while the planner runs: it waits on its subprocess.
    with ThreadPoolExecutor(max_workers=1) as pool:
        parsing = pool.submit(Simulator, domain_text, problem_text)
        failure: PlannerError | PDDLError | None = None
        with tempfile.TemporaryDirectory(prefix="nsm-plan-") as tmp:
            domain_file, problem_file = Path(tmp) / "domain.pddl", Path(tmp) / "problem.pddl"
            domain_file.write_text(domain_text)
            problem_file.write_text(problem_text)
            try:
                if planner == "auto":
                    result = _auto(domain_file, problem_file, timeout, search)
                else:
                    result = get_planner(planner).solve(domain_file, problem_file, timeout, search)
            except (PlannerError, PDDLError) as exc:
                failure = exc
        simulator = parsing.result()  # malformed PDDL is reported before the planner's error
    if failure is not None:
        raise failure
    if isinstance(result, Unsolvable):
        raise UnsolvableProblemError(f"{result.planner} ({result.search}): {result.reason}")
    if isinstance(result, Timeout):
        raise PlannerTimeoutError(
            f"{result.planner} ({result.search}) found no plan within {timeout:g} s"
        )
    simulator.validate(result.steps)
    return Plan(
        result.steps, result.planner, result.search, result.optimal, result.seconds, True, result.notes
    )


def _auto(domain_file: Path, problem_file: Path, timeout: float, search: str | None) -> PlanResult:
    start = time.monotonic()
    for name, optimal, satisficing in AUTO_ORDER:
        planner = PLANNERS[name]()
        if not planner.available():
            continue
        chosen = f"auto: {name} is the best installed planner"
        if search is not None:
            result = planner.solve(domain_file, problem_file, timeout, search)
            return result.with_notes(chosen) if isinstance(result, Plan) else result
        share = min(OPTIMAL_SHARE * timeout, OPTIMAL_BUDGET)
        result = planner.solve(domain_file, problem_file, share, optimal)
        if not isinstance(result, Timeout):
            if isinstance(result, Plan):
                return result.with_notes(chosen, f"optimal {optimal} search finished")
            return result
        left = timeout - (time.monotonic() - start)
        result = planner.solve(domain_file, problem_file, max(left, 0.01), satisficing)
        note = (
            f"optimal {optimal} search did not finish in its {share:.3g} s share (large state space):"
            f" {satisficing} took over"
        )
        return result.with_notes(chosen, note) if isinstance(result, Plan) else result
    raise PlannerNotFoundError("no planner is installed: pip install pyperplan or 'nsm-agent[fast-downward]'")
