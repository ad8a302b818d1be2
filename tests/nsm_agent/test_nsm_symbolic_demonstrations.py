"""Learning from the demonstrations alone, read open-world, verified on complete graphs."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import pytest
from test_nsm_learner import reachable

from nsm_agent.cli import main
from nsm_agent.symbolic.bisimulation import merge_observed
from nsm_agent.symbolic.graph import read_node_transitions
from nsm_agent.symbolic.learned_domain import first_demonstrations, learn_domain
from nsm_agent.symbolic.learner.anchors import support_of
from nsm_agent.symbolic.learner.search import LearnerConfig, learn_schema
from nsm_agent.symbolic.learner.verify import VerificationError, find_valuation

ROOT = Path(__file__).resolve().parents[2]
REAL = ROOT / "tests" / "fixtures" / "nsm-50" / "node_transitions.json"
pytestmark = pytest.mark.skipif(not REAL.is_file(), reason="tests/fixtures/nsm-50 is not checked out")


@pytest.fixture(scope="module")
def demos():
    data = read_node_transitions(REAL)
    return [merge_observed(g) for g in data.of_kind("demonstrations")]


def test_first_k_demonstrations(demos) -> None:
    full = first_demonstrations(demos, None)
    assert (len(full.nodes), len(full.edges)) == (68, 48)  # 50 demonstrations, 2 repeated
    ten = first_demonstrations(demos, 10)
    assert sorted({ep for e in ten.edges for ep in e.episodes}) == list(range(10))
    touched = {i for e in ten.edges for i in (e.source, e.target)}
    assert touched == {n.index for n in ten.nodes}
    with pytest.raises(ValueError, match=r"demonstrations must be 1\.\.50"):
        first_demonstrations(demos, 51)


def test_open_world_learner_explains_every_demonstrated_edge(demos) -> None:
    graph = first_demonstrations(demos, 25)
    model = learn_schema(graph, LearnerConfig(threads=2), open_world=True)
    v = model.valuation
    for k, e in enumerate(graph.edges):
        name, args = v.actions[k]
        action = model.domain.action(name)
        assert action.applicable(v.state(e.source), args)
        assert action.apply(v.state(e.source), args) - v.statics == v.fluents[e.target]
    # distinct observed states get distinct valuations
    assert len(set(v.fluents)) == len(graph.nodes)
    # an object absent from a node's scene takes part in none of its atoms
    for n in graph.nodes:
        assert all(set(f[1:]) <= set(n.objects) for f in v.fluents[n.index])
    # closed-world, the same graph has no such domain: a missing edge would mean "impossible"
    with pytest.raises(VerificationError):
        find_valuation(model.domain, graph)


def test_learn_from_demonstrations_records_held_out_verdicts(tmp_path: Path) -> None:
    learned = learn_domain(REAL, tmp_path, config=LearnerConfig(threads=2), source="demonstrations", demonstrations=10)
    r = learned.report
    assert (r.source, r.demonstrations, r.training_graph) == ("demonstrations", 10, "demonstrations[:10]")
    assert r.canonical
    rows = {c.blocks: c for c in r.held_out}
    assert sorted(rows) == [2, 3]  # the file's complete graphs, largest of each size
    g3 = read_node_transitions(REAL).graph(rows[3].name)
    # the verdict agrees with an independent search from the grounded start state
    init = learned.ground_state(g3.nodes[0].objects)
    statics = frozenset(f for f in init if learned.domain.predicate(f[0]).static)
    states, edges = reachable(learned.domain, g3.objects, init - statics, statics)
    same = len(states) == len(g3.nodes) and len(edges) == len({(e.source, e.target) for e in g3.edges})
    assert rows[3].isomorphic == same
    assert rows[3].ok == same
    saved = json.loads((tmp_path / "learning.json").read_text())
    assert saved["source"] == "demonstrations" and len(saved["held_out"]) == 2
    assert "From 10 demonstrations alone" in learned.domain_pddl
    assert "read open-world" in (tmp_path / "report.md").read_text()


def test_command_line_checks_its_arguments(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = str(tmp_path / "m")
    assert main(["learn-domain", "--graph", str(REAL), "--out", out, "--demonstrations", "5"]) == 2
    assert "--demonstrations K needs --learn-from demonstrations" in capsys.readouterr().err
    args = ["learn-domain", "--graph", str(REAL), "--out", out, "--learn-from", "demonstrations",
            "--demonstrations", "99"]
    assert main(args) == 2
    assert "demonstrations must be 1..50" in capsys.readouterr().err


def _relation(n, x: str, y: str) -> tuple:
    """The observed contact relation of x and y in node n (what geometric.lp ties truth to)."""
    sup = {o: support_of(n.objects, o) for o in n.objects}
    covered = {s for s in sup.values() if s is not None}
    if x == y:
        return ("self", n.objects[x].kind, x in covered)
    return ("pair", n.objects[x].kind, n.objects[y].kind, sup[x] == y, sup[y] == x)


def test_geometric_bias_makes_truth_a_function_of_the_observed_relation(demos) -> None:
    graph = first_demonstrations(demos, 10)
    free = learn_schema(graph, LearnerConfig(threads=2), open_world=True)
    tied = learn_schema(graph, LearnerConfig(threads=2), open_world=True, geometric=True)

    def conflicts(model) -> int:
        truth: dict[tuple, set[bool]] = {}
        [p] = [p for p in model.domain.fluents if p.arity == 2]
        for n in graph.nodes:
            for x in n.objects:
                for y in n.objects:
                    key = _relation(n, x, y)
                    truth.setdefault(key, set()).add((p.name, x, y) in model.valuation.fluents[n.index])
        return sum(len(v) > 1 for v in truth.values())

    assert conflicts(tied) == 0
    assert conflicts(free) > 0  # without the bias the same relation is true in one node, false in another


def test_specific_bias_keeps_every_precondition_the_demonstrations_share(demos) -> None:
    graph = first_demonstrations(demos, 10)
    model = learn_schema(graph, LearnerConfig(threads=2), open_world=True, geometric=True, specific=True)
    v = model.valuation
    for action in model.domain.actions:
        edges = [(k, e) for k, e in enumerate(graph.edges) if v.actions[k][0] == action.name]
        for p in model.domain.predicates:
            for args in itertools.product(range(1, action.arity + 1), repeat=p.arity):
                always = all(
                    (p.name, *(v.actions[k][1][i - 1] for i in args)) in v.state(e.source) for k, e in edges
                )
                if always:
                    assert any(a.predicate == p.name and a.args == args for a in action.pre), (p.name, args)


def test_biases_are_checked(demos, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    graph = first_demonstrations(demos, 10)
    with pytest.raises(ValueError, match="open_world=True"):
        learn_schema(graph, LearnerConfig(threads=1), geometric=True)
    with pytest.raises(ValueError, match=r"unknown biases \['bogus'\]; choose from \['geometric', 'specific'\]"):
        learn_domain(REAL, None, source="demonstrations", biases=("bogus",))
    assert main(["learn-domain", "--graph", str(REAL), "--out", str(tmp_path), "--bias", "geometric"]) == 2
    assert "--bias needs --learn-from demonstrations" in capsys.readouterr().err
