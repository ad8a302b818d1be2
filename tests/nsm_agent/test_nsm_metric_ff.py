"""Metric-FF: transcript parser, process handling with stand-in binaries, real binary if present."""

from __future__ import annotations

import stat
import time
from pathlib import Path

import nsm_hanoi_world as world
import pytest

from nsm_agent.symbolic.learned_domain import LearnedDomain
from nsm_agent.symbolic.pddl_io import PDDLError
from nsm_agent.symbolic.planners import (
    PlannerNotFoundError,
    PlannerTimeoutError,
    PlanStep,
    UnsolvableProblemError,
    plan,
)
from nsm_agent.symbolic.planners.base import PlannerFailedError
from nsm_agent.symbolic.planners.metric_ff import ENV_VAR, MetricFF, find_binary, parse_ff_output

HEADER = """
ff: parsing domain file
domain 'NSM-LEARNED' defined
 ... done.
ff: parsing problem file
problem 'TOWER3' defined
 ... done.


no metric specified. plan length assumed.

checking for cyclic := effects --- OK.

ff: search configuration is EHC, if that fails then  best-first on 1*g(s) + 5*h(s) where
    metric is  plan length

Cueing down from goal distance:    3 into depth [1]
                                   2            [1]
                                   1            [1]
                                   0

"""
PLAN = HEADER + """ff: found legal plan as follows

step    0: MOVE BLOCK1 BLOCK2 RIGHT
        1: MOVE BLOCK2 BLOCK3 MIDDLE
        2: MOVE BLOCK1 RIGHT BLOCK2
""" + "     \n" + """
time spent:    0.00 seconds instantiating 36 easy, 0 hard action templates
               0.00 seconds reachability analysis, yielding 31 facts and 36 actions
               0.00 seconds creating final representation with 31 relevant facts, 0 relevant fluents
               0.00 seconds computing LNF
               0.00 seconds building connectivity graph
               0.00 seconds searching, evaluating 4 states, to a max depth of 1
               0.00 seconds total time

"""
TOY_DOMAIN = """(define (domain toy) (:requirements :strips)
  (:predicates (at ?x) (next ?x ?y))
  (:action step :parameters (?x ?y) :precondition (and (at ?x) (next ?x ?y))
   :effect (and (at ?y) (not (at ?x)))))"""
TOY_PROBLEM = "(define (problem p) (:domain toy) (:objects a b c) (:init (at a) (next a b) (next b c)) (:goal (at c)))"


def test_parses_a_plan() -> None:
    out = parse_ff_output(PLAN, 0)
    assert out.steps == (
        PlanStep("move", ("block1", "block2", "right")),
        PlanStep("move", ("block2", "block3", "middle")),
        PlanStep("move", ("block1", "right", "block2")),
    )


def test_parses_empty_plan_and_unsolvable() -> None:
    assert parse_ff_output(HEADER + "ff: goal can be simplified to TRUE. The empty plan solves it\n", 1).steps == ()
    out = parse_ff_output(HEADER + "ff: goal can be simplified to FALSE. No plan will solve it\n", 0)
    assert out.steps is None and "FALSE" in (out.unsolvable or "")
    text = (HEADER + "Enforced Hill-climbing failed !\nswitching to Best-first Search now.\n\n"
            "best first search space empty! problem proven unsolvable.\n")
    out = parse_ff_output(text, 0)
    assert out.steps is None and out.unsolvable == "problem proven unsolvable"


def test_syntax_errors_and_unreadable_output() -> None:
    with pytest.raises(PDDLError, match="syntax error in line 3"):
        parse_ff_output("\nff: parsing domain file\nsyntax error in line 3, ':ACTOIN':\n'(' expected\n", 1)
    with pytest.raises(PlannerFailedError, match="MAX_PLAN_LENGTH"):
        parse_ff_output(HEADER + "\n\nincrease MAX_PLAN_LENGTH! currently 500\n\n", 1)
    with pytest.raises(PlannerFailedError, match="exited with code 139"):
        parse_ff_output("Segmentation fault\n", 139)
    with pytest.raises(PlannerFailedError, match="not numbered"):
        parse_ff_output("ff: found legal plan as follows\n\nstep    1: STEP A B\n", 0)


def _script(path: Path, body: str) -> Path:
    path.write_text("#!/bin/sh\n" + body)
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return path


def test_missing_binary_says_how_to_supply_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "no-such-ff"))
    with pytest.raises(PlannerNotFoundError, match=f"{ENV_VAR}=.*no-such-ff is not an executable file"):
        plan(TOY_DOMAIN, TOY_PROBLEM, planner="metric-ff")
    monkeypatch.delenv(ENV_VAR)
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(PlannerNotFoundError,
                       match=f"set {ENV_VAR}=/path/to/ff, or put an executable named 'ff' on PATH"):
        find_binary()
    assert not MetricFF().available()


def test_stand_in_binary_plan_is_parsed_and_validated(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    args = tmp_path / "args.txt"
    transcript = ("ff: found legal plan as follows\\n\\nstep    0: STEP A B\\n        1: STEP B C\\n\\n"
                  "time spent: 0.00 seconds\\n")
    ff = _script(tmp_path / "ff", f'echo "$@" > {args}\nprintf "{transcript}"\n')
    monkeypatch.setenv(ENV_VAR, str(ff))
    result = plan(TOY_DOMAIN, TOY_PROBLEM, planner="metric-ff", search="3")
    assert result.steps == (PlanStep("step", ("a", "b")), PlanStep("step", ("b", "c")))
    assert result.validated and not result.optimal and result.search == "-s 3"
    words = args.read_text().split()
    assert words[0] == "-o" and words[1].endswith("domain.pddl")
    assert words[2] == "-f" and words[3].endswith("problem.pddl") and words[4:] == ["-s", "3"]


def test_stand_in_binary_unsolvable(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(ENV_VAR, str(_script(tmp_path / "ff",
                                            'echo "best first search space empty! problem proven unsolvable."\n')))
    with pytest.raises(UnsolvableProblemError, match=r"metric-ff.*problem proven unsolvable"):
        plan(TOY_DOMAIN, TOY_PROBLEM, planner="metric-ff")


def test_timeout_kills_the_process_group(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pid_file = tmp_path / "child.pid"
    ff = _script(tmp_path / "ff", f"sleep 60 &\necho $! > {pid_file}\nsleep 60\n")
    monkeypatch.setenv(ENV_VAR, str(ff))
    start = time.monotonic()
    with pytest.raises(PlannerTimeoutError, match="metric-ff"):
        plan(TOY_DOMAIN, TOY_PROBLEM, planner="metric-ff", timeout=0.5)
    assert time.monotonic() - start < 5
    child = int(pid_file.read_text())
    for _ in range(100):  # killed; gone or a zombie waiting to be reaped
        if not _alive(child):
            break
        time.sleep(0.05)
    else:
        pytest.fail(f"the planner's child process {child} survived the timeout")


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state not in ("Z", "X")


def _real_ff() -> str | None:
    try:
        return str(find_binary())
    except PlannerNotFoundError:
        return None


@pytest.mark.skipif(_real_ff() is None,
                    reason=f"no Metric-FF binary: set {ENV_VAR}=/path/to/ff (or put ff on PATH) to run")
@pytest.mark.parametrize("n", [3, 4, 5])
def test_real_metric_ff_on_learned_domain(learned: LearnedDomain, n: int) -> None:
    problem = learned.problem_from_poses(world.tower_objects(n, 0), world.tower_objects(n, 2))
    result = plan(learned.domain_pddl, problem, planner="metric-ff", search="0", timeout=120)
    assert result.validated and len(result) >= 2**n - 1
