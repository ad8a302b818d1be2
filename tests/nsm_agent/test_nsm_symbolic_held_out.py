"""`learn-domain --verify-up-to N`: verification on larger complete games, in the report."""

from __future__ import annotations

import json
import shutil
import sys
from dataclasses import replace
from pathlib import Path

import nsm_hanoi_world as world
import pytest

from nsm_agent.cli import main
from nsm_agent.symbolic import held_out
from nsm_agent.symbolic.held_out import HeldOutError, HeldOutGraph, block_count, graphs_up_to
from nsm_agent.symbolic.isomorphism import explore, matches
from nsm_agent.symbolic.learned_domain import LearnedDomain, check_held_out


@pytest.fixture(scope="module")
def bigger_files(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    d = tmp_path_factory.mktemp("bigger")
    return [world.write(world.single_graph_file(range(1, n + 1)), d / f"blocks{n}.json") for n in (4, 5)]


def test_report_shows_verification_on_four_and_five_blocks(
    nsm_file: Path, bigger_files: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "model"
    args = ["learn-domain", "--graph", str(nsm_file), "--out", str(out), "--verify-up-to", "5",
            "--verify-graphs", *map(str, bigger_files)]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "held out: feasible/blocks-1-2-3-4 (4 blocks, 81 nodes, 240 edges): isomorphic" in printed
    assert "held out: feasible/blocks-1-2-3-4-5 (5 blocks, 243 nodes, 726 edges): isomorphic" in printed
    report = json.loads((out / "learning.json").read_text())
    rows = {c["blocks"]: c for c in report["held_out"]}
    assert sorted(rows) == [4, 5]
    assert (rows[4]["nodes"], rows[4]["edges"], rows[5]["nodes"], rows[5]["edges"]) == (81, 240, 243, 726)
    assert all(r["ok"] and r["isomorphic"] and r["seconds"] > 0 for r in rows.values())
    assert (rows[5]["reachable_states"], rows[5]["reachable_edges"]) == (243, 726)
    assert rows[5]["origin"] == str(bigger_files[1])
    md = (out / "report.md").read_text()
    assert "## Held-out complete graphs" in md and "| `feasible/blocks-1-2-3-4-5` | 5 | 243 | 726 | yes | yes |" in md
    assert LearnedDomain.load(out).report.held_out[1].isomorphic is True


def test_a_wrong_domain_is_reported_not_isomorphic(learned: LearnedDomain, bigger_files: list[Path]) -> None:
    """Drop the static precondition (sizes): 4 blocks are then not reproduced, and the
    report says so with what the domain does reach instead of raising."""
    [g4] = [h for h in held_out.feasible_graphs(bigger_files[0]) if h.blocks == 4]
    d = learned.domain
    static = {p.name for p in d.statics}
    move = d.actions[0]
    weaker = replace(d, actions=(replace(move, pre=tuple(a for a in move.pre if a.predicate not in static)),))
    check = check_held_out(weaker, learned.grounder, g4, time_limit=60)
    assert (check.ok, check.isomorphic) == (False, False)
    assert "no valuation of its 81 nodes" in check.reason
    assert check.reachable_states is None or check.reachable_states != 81 or check.reachable_edges != 240
    ok = check_held_out(d, learned.grounder, g4, time_limit=60)
    assert (ok.ok, ok.isomorphic, ok.reachable_states, ok.reachable_edges) == (True, True, 81, 240)


def test_isomorphism_check_is_independent_of_the_verifier(learned: LearnedDomain, graph4) -> None:
    v = learned.verify(graph4)
    space = explore(learned.domain, v.objects, v.fluents[0], v.statics, 10_000)
    assert matches(graph4, space, dict(enumerate(v.fluents)))
    # a graph with one edge removed is no longer the domain's state space
    fewer = replace(graph4, edges=graph4.edges[1:])
    assert not matches(fewer, space, dict(enumerate(v.fluents)))


def test_sizes_the_file_has_are_not_fetched_again(nsm_file: Path, bigger_files: list[Path]) -> None:
    have = held_out.feasible_graphs(nsm_file)
    assert max(h.blocks for h in have) == 3
    assert graphs_up_to(3, have) == []
    got = graphs_up_to(5, have, bigger_files)
    assert [(h.blocks, block_count(h.graph)) for h in got] == [(4, 4), (5, 5)]


def test_without_hanoi_env_or_a_file_the_error_says_what_to_do(
    nsm_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # an interpreter directory and PATH on which no `hanoi-env` executable exists
    monkeypatch.setattr(sys, "executable", str(tmp_path / "bin" / "python"))
    monkeypatch.setenv("PATH", str(tmp_path))
    assert shutil.which("hanoi-env") is None
    with pytest.raises(HeldOutError, match=r"--verify-graphs FILE .* install hanoi-env"):
        held_out.collect(4)
    code = main(["learn-domain", "--graph", str(nsm_file), "--out", str(tmp_path / "m"), "--verify-up-to", "4"])
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("nsm-agent: error: a complete 4-block graph is not in the learning file")
    with pytest.raises(HeldOutError, match="1 to 7 blocks"):
        held_out.collect(8)


@pytest.mark.slow
@pytest.mark.skipif(held_out._collector() is None, reason="hanoi-env is not installed")
def test_collector_written_graph_in_the_report(nsm_file: Path, tmp_path: Path) -> None:
    """The real hanoi-env collector, run as a subprocess (one 4-block demonstration, ~30 s)."""
    [g4] = graphs_up_to(4, held_out.feasible_graphs(nsm_file))
    assert isinstance(g4, HeldOutGraph) and g4.origin.startswith("hanoi-env collect --preset nsm-50")
    assert (g4.blocks, len(g4.graph.nodes), len(g4.graph.edges)) == (4, 81, 240)
    out = tmp_path / "model"
    assert main(["learn-domain", "--graph", str(nsm_file), "--out", str(out), "--verify-up-to", "4"]) == 0
    [row] = json.loads((out / "learning.json").read_text())["held_out"]
    assert (row["blocks"], row["ok"], row["isomorphic"]) == (4, True, True)
