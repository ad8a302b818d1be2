"""Planners behind one interface: results, validation, errors, timeouts, the auto choice."""

from __future__ import annotations

import time

import nsm_hanoi_world as world
import pytest

from nsm_agent.symbolic import planners
from nsm_agent.symbolic.learned_domain import LearnedDomain
from nsm_agent.symbolic.pddl_io import PDDLError
from nsm_agent.symbolic.planners import (
    InvalidPlanError,
    PlannerError,
    PlannerNotFoundError,
    PlannerTimeoutError,
    PlanStep,
    UnsolvableProblemError,
    installed_planners,
    plan,
    validate_plan,
)

TOY_DOMAIN = """(define (domain toy) (:requirements :strips)
  (:predicates (at ?x) (next ?x ?y))
  (:action step :parameters (?x ?y) :precondition (and (at ?x) (next ?x ?y))
   :effect (and (at ?y) (not (at ?x)))))"""
TOY_PROBLEM = "(define (problem p) (:domain toy) (:objects a b c) (:init (at a) (next a b) (next b c)) (:goal (at c)))"
TOY_UNSOLVABLE = ("(define (problem q) (:domain toy) (:objects a b c) "
                  "(:init (at a) (next a b) (next c b)) (:goal (at c)))")
PIP_PLANNERS = [p for p in ("fast-downward", "pyperplan") if p in installed_planners()]


def tower_problem(learned: LearnedDomain, n: int) -> str:
    return learned.problem_from_poses(world.tower_objects(n, 0), world.tower_objects(n, 2), name=f"tower{n}")


@pytest.mark.parametrize("planner", PIP_PLANNERS)
def test_toy_plan_is_parsed_and_validated(planner: str) -> None:
    result = plan(TOY_DOMAIN, TOY_PROBLEM, planner=planner)
    assert result.steps == (PlanStep("step", ("a", "b")), PlanStep("step", ("b", "c")))
    assert result.validated and result.planner == planner and result.optimal


@pytest.mark.parametrize("planner", PIP_PLANNERS)
def test_unsolvable_is_a_typed_error(planner: str) -> None:
    with pytest.raises(UnsolvableProblemError, match=planner):
        plan(TOY_DOMAIN, TOY_UNSOLVABLE, planner=planner)


def test_malformed_pddl_is_reported_before_running(tmp_path) -> None:
    with pytest.raises(PDDLError, match="malformed PDDL problem"):
        plan(TOY_DOMAIN, TOY_PROBLEM[:-2], planner="auto")
    with pytest.raises(PDDLError, match="malformed PDDL domain"):
        plan(TOY_DOMAIN.replace("(:action", "(:actoin"), TOY_PROBLEM)


def test_unknown_planner_and_search() -> None:
    with pytest.raises(PlannerNotFoundError, match="unknown planner 'lpg'"):
        plan(TOY_DOMAIN, TOY_PROBLEM, planner="lpg")
    with pytest.raises(PlannerError, match="has no search 'dfs'"):
        plan(TOY_DOMAIN, TOY_PROBLEM, planner="pyperplan", search="dfs")


def test_validation_catches_bad_plans() -> None:
    with pytest.raises(InvalidPlanError, match=r"step 0 \(step b c\) is not applicable: \(at b\) does not hold"):
        validate_plan(TOY_DOMAIN, TOY_PROBLEM, [PlanStep("step", ("b", "c"))])
    with pytest.raises(InvalidPlanError, match="ends without the goal"):
        validate_plan(TOY_DOMAIN, TOY_PROBLEM, [PlanStep("step", ("a", "b"))])
    with pytest.raises(InvalidPlanError, match="no action 'jump'"):
        validate_plan(TOY_DOMAIN, TOY_PROBLEM, [PlanStep("jump", ("a",))])
    with pytest.raises(InvalidPlanError, match="takes 2 arguments"):
        validate_plan(TOY_DOMAIN, TOY_PROBLEM, [PlanStep("step", ("a",))])
    with pytest.raises(InvalidPlanError, match="unknown objects"):
        validate_plan(TOY_DOMAIN, TOY_PROBLEM, [PlanStep("step", ("a", "zz"))])
    validate_plan(TOY_DOMAIN, TOY_PROBLEM, [PlanStep("step", ("a", "b")), PlanStep("step", ("b", "c"))])


@pytest.mark.parametrize(("planner", "search"), [("pyperplan", "bfs"), ("fast-downward", "lmcut")])
def test_timeout_is_enforced(learned: LearnedDomain, planner: str, search: str) -> None:
    if planner not in installed_planners():
        pytest.skip(f"{planner} is not installed")
    problem = tower_problem(learned, 10)  # pyperplan bfs needs seconds, LM-cut A* more
    start = time.monotonic()
    with pytest.raises(PlannerTimeoutError, match=r"found no plan within 0\.5 s"):
        plan(learned.domain_pddl, problem, planner=planner, search=search, timeout=0.5)
    assert time.monotonic() - start < 5


@pytest.mark.skipif("fast-downward" not in installed_planners(), reason="Fast Downward is not installed")
def test_auto_prefers_optimal_blind_search_and_falls_back(learned: LearnedDomain, monkeypatch) -> None:
    problem = tower_problem(learned, 4)
    result = plan(learned.domain_pddl, problem)
    assert (result.planner, result.search, result.optimal, len(result)) == ("fast-downward", "blind", True, 15)
    assert "auto: fast-downward is the best installed planner" in result.notes
    # a state space too big for the optimal share hands over to lama-first
    monkeypatch.setattr(planners, "OPTIMAL_BUDGET", 0.01)
    result = plan(learned.domain_pddl, problem)
    assert (result.search, result.optimal) == ("lama-first", False)
    assert any("lama-first took over" in n for n in result.notes)


def test_auto_without_fast_downward_uses_pyperplan(learned: LearnedDomain, monkeypatch) -> None:
    monkeypatch.setattr(planners.FastDownward, "available", lambda self: False)
    result = plan(learned.domain_pddl, tower_problem(learned, 3))
    assert (result.planner, result.search, len(result)) == ("pyperplan", "bfs", 7)
