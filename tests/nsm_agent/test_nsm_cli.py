"""The nsm-agent command line."""

from __future__ import annotations

import json
from pathlib import Path

import nsm_hanoi_world as world
import pytest

from nsm_agent.cli import main


def test_learn_domain_output(learned_dir: Path) -> None:
    # (the session fixture ran `nsm-agent learn-domain`; here its outputs are checked)
    assert (learned_dir / "domain.pddl").read_text().count("(:action") == 1


def test_ground_then_plan(learned_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    state = world.write({"objects": world.tower_objects(3, 0)}, tmp_path / "start.json")
    goal = world.write({"objects": world.tower_objects(3, 1)}, tmp_path / "goal.json")
    problem = tmp_path / "problem.pddl"
    assert main(["ground", "--model", str(learned_dir), "--state", str(state), "--goal", str(goal),
                 "--out", str(problem)]) == 0
    assert "(:goal (and" in problem.read_text()
    assert main(["ground", "--model", str(learned_dir), "--state", str(state)]) == 0
    facts = capsys.readouterr().out.split("\n")
    assert len([f for f in facts if f.startswith("(")]) > 3
    assert main(["plan", "--domain", str(learned_dir / "domain.pddl"), "--problem", str(problem), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["steps"]) == 7 and out["validated"] and out["optimal"]
    assert main(["plan", "--domain", str(learned_dir / "domain.pddl"), "--problem", str(problem),
                 "--planner", "pyperplan"]) == 0
    captured = capsys.readouterr()
    assert len(captured.out.strip().splitlines()) == 7
    assert "pyperplan (bfs, optimal)" in captured.err and "validated" in captured.err


def test_planners_lists_what_is_installed(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["planners"]) == 0
    out = capsys.readouterr().out
    assert "pyperplan: installed" in out and "metric-ff:" in out and "fast-downward:" in out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["learn-domain", "--graph", "{bad}", "--out", "{tmp}/o"], "not a JSON file"),
        (["learn-domain", "--graph", "{tmp}/none.json", "--out", "{tmp}/o"], "no such file"),
        (["plan", "--domain", "{bad}", "--problem", "{bad}"], "malformed PDDL domain"),
        (["ground", "--model", "{tmp}", "--state", "{bad}"], "is not a learned-domain directory"),
    ],
)
def test_bad_input_is_one_line_with_exit_code_2(tmp_path: Path, args: list[str], message: str, capsys) -> None:
    bad = tmp_path / "bad.txt"
    bad.write_text("{{ not json (nor pddl")
    argv = [a.format(bad=bad, tmp=tmp_path) for a in args]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("nsm-agent: error:") and message in err


def test_no_model_is_reported_with_the_limits_tried(nsm_file: Path, tmp_path: Path, capsys) -> None:
    argv = ["learn-domain", "--graph", str(nsm_file), "--out", str(tmp_path / "o"), "--max-predicates", "1"]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.startswith("nsm-agent: error: no domain within the search limits explains")
    assert "hyperparameters tried (8, 0 timed out)" in err
    assert not (tmp_path / "o").exists()
