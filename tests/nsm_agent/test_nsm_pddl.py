"""PDDL output of learned domains and problems, and parsing it back."""

from __future__ import annotations

import pytest

from nsm_agent.symbolic.domain import ActionSchema, Atom, Domain, Predicate
from nsm_agent.symbolic.pddl_io import (
    DISTINCT,
    PDDLError,
    domain_to_pddl,
    parse_domain,
    parse_problem,
    problem_to_pddl,
)

# A toy domain (a token on a line of cells), with an inequality constraint.
TOY = Domain(
    "toy",
    (Predicate("at", 1, False), Predicate("next", 2, True)),
    (
        ActionSchema(
            "step",
            2,
            pre=(Atom("at", (1,)), Atom("next", (1, 2))),
            add=(Atom("at", (2,)),),
            delete=(Atom("at", (1,)),),
            distinct=((1, 2),),
        ),
    ),
)


def test_domain_text_is_strips_and_parses() -> None:
    text = domain_to_pddl(TOY, "first line\nsecond line")
    assert text.startswith("; first line\n; second line\n(define (domain toy)")
    assert "(:requirements :strips)" in text
    assert f"({DISTINCT} ?x1 ?x2)" in text
    assert "(not (at ?x1))" in text and "(not (=" not in text
    parsed = parse_domain(text)
    [action] = parsed.actions
    assert action.name == "step" and len(action.parameters) == 2
    assert {p.name for p in parsed.predicates} == {"at", "next", DISTINCT}


def test_problem_adds_distinct_facts_and_parses() -> None:
    text = problem_to_pddl(TOY, ["a", "b", "c"], {("at", "a"), ("next", "a", "b")}, {("at", "b")}, "p1")
    problem = parse_problem(text)
    init = {(str(f.name), *(str(t.name) for t in f.terms)) for f in problem.init}
    assert (DISTINCT, "a", "b") in init and (DISTINCT, "b", "a") in init and (DISTINCT, "a", "a") not in init
    assert len([f for f in init if f[0] == DISTINCT]) == 6


def test_domain_without_inequalities_has_no_distinct() -> None:
    plain = Domain("plain", TOY.predicates,
                   (ActionSchema("step", 2, TOY.actions[0].pre, TOY.actions[0].add, TOY.actions[0].delete),))
    assert DISTINCT not in domain_to_pddl(plain)
    assert DISTINCT not in problem_to_pddl(plain, ["a", "b"], {("at", "a")}, {("at", "b")})


@pytest.mark.parametrize(
    ("init", "goal", "message"),
    [
        ({("at", "a")}, set(), "the goal is empty"),
        ({("at", "z")}, {("at", "b")}, r"\(at z\) names objects \['z'\]"),
        ({("near", "a")}, {("at", "b")}, r"\(near a\) does not match a predicate"),
        ({("at", "a", "b")}, {("at", "b")}, r"\(at a b\) does not match"),
    ],
)
def test_bad_problems_are_refused(init, goal, message: str) -> None:
    with pytest.raises(PDDLError, match=message):
        problem_to_pddl(TOY, ["a", "b"], init, goal)


def test_malformed_pddl_is_a_typed_error(tmp_path) -> None:
    with pytest.raises(PDDLError, match="malformed PDDL domain"):
        parse_domain("(define (domain broken) (:predicates (p ?x)) "
                     "(:action a :parameters (?x) :precondition (and (p ?x))")
    with pytest.raises(PDDLError, match="malformed PDDL problem"):
        parse_problem("(define (problem p) (:domain d) (:objects a) (:init (p a) (:goal (p a)))")
    with pytest.raises(PDDLError, match="cannot read PDDL file"):
        parse_domain(tmp_path / "missing.pddl")


def test_a_malformed_pddl_text_leaves_tracebacks_whole() -> None:
    """The pddl parser sets sys.tracebacklimit to 0 and leaves it there when parsing fails;
    afterwards every traceback the process formats would be empty."""
    import sys
    import traceback

    had, old = hasattr(sys, "tracebacklimit"), getattr(sys, "tracebacklimit", None)
    with pytest.raises(PDDLError):
        parse_domain("(define (domain broken) (:predicates (p ?x)) (:action a :parameters (?x)")
    with pytest.raises(PDDLError):
        parse_problem("(define (problem p) (:domain d) (:objects a) (:init (p a) (:goal (p a)))")
    parse_domain(domain_to_pddl(TOY))
    assert hasattr(sys, "tracebacklimit") == had and getattr(sys, "tracebacklimit", None) == old

    def fails() -> None:
        raise RuntimeError("boom")

    try:
        fails()
    except RuntimeError as err:
        assert "in fails" in "".join(traceback.format_exception(type(err), err, err.__traceback__))
