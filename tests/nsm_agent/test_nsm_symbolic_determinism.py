"""Learning is reproducible: same file and seed, same bytes, on any number of threads."""

from __future__ import annotations

import hashlib
from dataclasses import replace
from pathlib import Path

import pytest

from nsm_agent.cli import main
from nsm_agent.symbolic.domain import ActionSchema, Atom, Domain, Predicate
from nsm_agent.symbolic.graph import TransitionGraph
from nsm_agent.symbolic.learner.canonical import Renaming, canonical_form, choose
from nsm_agent.symbolic.learner.search import LearnerConfig, learn_schema
from nsm_agent.symbolic.learner.verify import find_valuation

ROOT = Path(__file__).resolve().parents[2]
REAL = ROOT / "tests" / "fixtures" / "nsm-50" / "node_transitions.json"
STABLE = ("domain.pddl", "domain.json", "grounding.json")  # learning.json and report.md hold timings


def hanoi_like() -> Domain:
    """move(x1, x2, x3) over on/clear (p1) and smaller (p2), as the learner spells it once."""
    return Domain(
        "d",
        (Predicate("p1", 2, False), Predicate("p2", 2, True)),
        (
            ActionSchema(
                "move",
                3,
                pre=(Atom("p1", (1, 1)), Atom("p1", (1, 3)), Atom("p1", (2, 2)), Atom("p2", (1, 2))),
                add=(Atom("p1", (1, 2)), Atom("p1", (3, 3))),
                delete=(Atom("p1", (1, 3)), Atom("p1", (2, 2))),
            ),
        ),
    )


def test_equivalent_spellings_have_one_canonical_form() -> None:
    d = hanoi_like()
    # the same domain with p1 read backwards and the last two parameters swapped
    other = Renaming({"p1": ("p1", True), "p2": ("p2", False)}, {"move": (1, 3, 2)}).domain(d)
    # and with p2 transposed too
    third = Renaming({"p1": ("p1", False), "p2": ("p2", True)}, {"move": (1, 2, 3)}).domain(d)
    assert len({str(canonical_form(x)[0]) for x in (d, other, third)}) == 1
    assert other != d and third != d
    # a genuinely different domain keeps a different canonical form
    weaker = replace(d, actions=(replace(d.actions[0], pre=d.actions[0].pre[1:]),))
    assert str(canonical_form(weaker)[0]) != str(canonical_form(d)[0])
    # choose() does not depend on the order it is given the candidates in
    assert choose([other, weaker, third])[1] == choose([third, other, weaker])[1]


def test_renaming_carries_the_valuation_along(graph3: TransitionGraph) -> None:
    model = learn_schema(graph3, LearnerConfig(threads=1))
    renamed = Renaming({"p1": ("p1", True), "p2": ("p2", True)}, {"move": (1, 3, 2)})
    domain, v = renamed.domain(model.domain), renamed.valuation(model.valuation)
    # the renamed valuation is one the verifier accepts for the renamed domain
    for k, (name, args) in enumerate(v.actions):
        e = graph3.edges[k]
        action = domain.action(name)
        assert action.applicable(v.state(e.source), args)
        assert action.apply(v.state(e.source), args) - v.statics == v.fluents[e.target]


def test_learner_gives_the_same_domain_whatever_the_threads_and_seed(graph3: TransitionGraph) -> None:
    runs = [learn_schema(graph3, LearnerConfig(threads=t, seed=s)) for t, s in ((2, 0), (2, 1), (1, 7), (2, 3))]
    assert all(r.canonical for r in runs)
    assert runs[0].equally_simple > 1  # the thread race had several equally simple domains to pick from
    assert {str(r.domain.to_json()) for r in runs} == {str(runs[0].domain.to_json())}
    # each is what the verifier finds with the chosen domain fixed
    find_valuation(runs[0].domain, graph3)


def _digests(out: Path) -> dict[str, str]:
    return {f: hashlib.sha256((out / f).read_bytes()).hexdigest() for f in STABLE}


@pytest.mark.skipif(not REAL.is_file(), reason="tests/fixtures/nsm-50 is not checked out")
def test_learn_domain_command_writes_the_same_bytes(tmp_path: Path) -> None:
    """Three runs on the real nsm-50 file, two threads, different seeds: identical files."""
    digests = []
    for seed in (0, 1, 2):
        out = tmp_path / f"run{seed}"
        args = ["learn-domain", "--graph", str(REAL), "--out", str(out), "--threads", "2", "--seed", str(seed)]
        assert main(args) == 0
        digests.append(_digests(out))
    assert digests[0] == digests[1] == digests[2]


@pytest.mark.skipif(not REAL.is_file(), reason="tests/fixtures/nsm-50 is not checked out")
def test_learning_from_demonstrations_writes_the_same_bytes(tmp_path: Path) -> None:
    """Open world many valuations are equally small; the grounding trained on the chosen
    one is reproducible too."""
    digests = []
    for seed in (0, 1):
        out = tmp_path / f"run{seed}"
        args = ["learn-domain", "--graph", str(REAL), "--out", str(out), "--threads", "2", "--seed", str(seed),
                "--learn-from", "demonstrations", "--demonstrations", "25"]
        assert main(args) == 0
        digests.append(_digests(out))
    assert digests[0] == digests[1]
