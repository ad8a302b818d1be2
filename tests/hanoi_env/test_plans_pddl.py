"""PDDL plan -> command text (issue 15, point 4): the symbolic planner's plans in Table III."""

import json

import pytest

from hanoi_env.benchmark.cli import main
from hanoi_env.benchmark.plans.grading import classify_plan, evaluate, optimal_plan_text
from hanoi_env.benchmark.plans.pddl import PddlPlanError, pddl_to_commands
from hanoi_env.task import Configuration, sample_configuration, solve

# 3-block queries: the paper's tower moves and seeded random starts and goals
QUERIES = [
    (Configuration.tower([1, 2, 3], "left"), Configuration.tower([1, 2, 3], "right")),
    (Configuration.tower([1, 2, 3], "middle"), Configuration.tower([1, 2, 3], "left")),
    (Configuration.tower([2, 3, 4], "right"), Configuration.tower([2, 3, 4], "middle")),
    *[(sample_configuration([1, 2, 3], seed), sample_configuration([1, 2, 3], 100 + seed)) for seed in range(6)],
]


def _name(x):
    return x if isinstance(x, str) else f"block{x}"


def pddl_plan(initial, goal, order):
    """``solve``'s optimal plan as PDDL text, arguments in ``order`` (moved/dest/source roles)."""
    lines, config = ["; an optimal plan"], initial
    for k, move in enumerate(solve(initial, goal)):
        roles = {"moved": f"block{move.block}", "dest": _name(move.onto if move.onto is not None else move.target),
                 "source": _name(config.below(move.block)), "area": move.source}
        lines.append(f"{k}: (MOVE {' '.join(roles[r] for r in order)})" if k % 2 else
                     f"(move {' '.join(roles[r] for r in order)})")
        config = config.apply(move)
    lines.append("; cost = 7 (unit cost)")
    return "\n".join(lines)


ORDERS = [("moved", "dest"), ("moved", "source", "dest"), ("dest", "moved", "source"), ("source", "dest", "moved"),
          ("moved", "area", "dest")]


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize(("initial", "goal"), QUERIES)
def test_optimal_pddl_plans_convert_and_classify_optimal(initial, goal, order):
    text = pddl_to_commands(initial, pddl_plan(initial, goal, order))
    assert text == optimal_plan_text(initial, goal)
    v = classify_plan(initial, goal, text)
    assert v.verdict == "optimal" and v.moves == v.optimal_moves == len(solve(initial, goal))


def test_the_paper_example_step():
    # blue on red on green, all left: (move block1 block2 right) moves blue from red to the right area
    start = Configuration.tower([1, 2, 3], "left")
    assert pddl_to_commands(start, "(move block1 block2 right)") == (
        "Pick the blue block.\nPlace the blue block in the right area.")
    assert pddl_to_commands(start, ["(move block1 right)", "(move block2 block3 middle)"]).splitlines()[-1] == (
        "Place the red block in the middle area.")
    # the source given as the area the block leaves
    assert pddl_to_commands(start, "(move block1 left right)") == pddl_to_commands(start, "(move block1 right)")


@pytest.mark.parametrize(("plan", "kind", "line", "match"), [
    ("(move block1 right)\n(move block3 middle)", "illegal", 2, "fits no legal move"),
    ("\n(move block2 right)", "illegal", 2, "fits no legal move"),
    ("move block1 right", "unparseable", 1, "not a PDDL action"),
    ("(move block1 table)", "unparseable", 1, "unknown object 'table'"),
])
def test_steps_that_are_no_legal_move(plan, kind, line, match):
    with pytest.raises(PddlPlanError, match=match) as err:
        pddl_to_commands(Configuration.tower([1, 2, 3], "left"), plan)
    assert (err.value.kind, err.value.line) == (kind, line)


def test_plans_command_reads_pddl_records(tmp_path, capsys):
    records = [{"planner": "nsm", "id": i, "initial": a.to_mapping(), "goal": b.to_mapping(),
                "plan": pddl_plan(a, b, ORDERS[i % len(ORDERS)]), "plan_format": "pddl"}
               for i, (a, b) in enumerate(QUERIES)]
    tower, goal = QUERIES[0]
    records.append({"planner": "broken", "initial": tower.to_mapping(), "goal": goal.to_mapping(),
                    "plan": "(move block3 right)", "plan_format": "pddl"})
    records.append({"planner": "broken", "initial": tower.to_mapping(), "goal": goal.to_mapping(),
                    "plan": "(move block1 right)", "plan_format": "pddl"})  # legal, not the goal
    path = tmp_path / "plans.jsonl"
    path.write_text("\n".join(json.dumps(r) for r in records) + "\n")
    assert main(["plans", str(path), "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert f"| Plans | {len(QUERIES)} | 2 |" in out and "| Optimal (%) | 100 [" in out
    verdicts = evaluate([{**r, "source": None} for r in records])
    assert [v["verdict"] for v in verdicts[:-2]] == ["optimal"] * len(QUERIES)
    assert {v["parse"] for v in verdicts[:-2]} == {"pddl"}
    assert verdicts[-2]["verdict"] == "invalid" and verdicts[-2]["line"] == 1
    assert "PDDL plan" in verdicts[-2]["reason"] and "no legal move" in verdicts[-2]["reason"]
    assert verdicts[-1]["verdict"] == "invalid" and "not the goal" in verdicts[-1]["reason"]
