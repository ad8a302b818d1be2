"""Plan classifier (Table III): hand-written optimal, suboptimal and invalid plans."""

import json

import pytest

from hanoi_env.benchmark.cli import main
from hanoi_env.benchmark.errors import PlanFileError
from hanoi_env.benchmark.plans.grading import classify_plan, load_plans, optimal_plan_text, parse_command
from hanoi_env.task import Configuration

TOWER2 = {"left": [2, 1]}
GOAL2 = {"right": [2, 1]}
TOWER3 = {"left": [3, 2, 1]}
GOAL3 = {"right": [3, 2, 1]}

OPTIMAL2 = """Pick the blue block.
Place the blue block in the middle area.
Pick the red block.
Place the red block in the right area.
Pick the blue block.
Place the blue block on the red block."""

# the paper's 3-block game, written out by hand (7 moves)
OPTIMAL3 = """1. Pick the blue block.
2. Place the blue block in the right area.
3. Pick the red block.
4. Place the red block in the middle area.
5. Pick the blue block.
6. Place the blue block on the red block.
7. Pick the green block.
8. Place the green block in the right area.
9. Pick the blue block.
10. Place the blue block in the left area.
11. Pick the red block.
12. Place the red block on the green block.
13. Pick the blue block.
14. Place the blue block on the red block."""

# reaches the goal, with a detour: blue goes right, then middle (5 moves instead of 3)
SUBOPTIMAL2 = """Pick the blue block.
Place the blue block in the right area.
Pick the blue block.
Place the blue block in the middle area.
Pick the red block.
Place the red block in the right area.
Pick the blue block.
Place the blue block on the red block."""


def test_optimal_plans():
    v = classify_plan(TOWER2, GOAL2, OPTIMAL2)
    assert (v.verdict, v.moves, v.optimal_moves, v.reason) == ("optimal", 3, 3, None)
    v = classify_plan(TOWER3, GOAL3, OPTIMAL3)
    assert (v.verdict, v.moves, v.optimal_moves) == ("optimal", 7, 7)
    assert classify_plan(TOWER3, GOAL3, optimal_plan_text(TOWER3, GOAL3)).verdict == "optimal"
    start = Configuration.from_mapping({"left": [4], "middle": [3, 1], "right": [2]})
    goal = Configuration.tower([1, 2, 3, 4], "right")
    assert classify_plan(start, goal, optimal_plan_text(start, goal)).verdict == "optimal"
    assert classify_plan(GOAL2, GOAL2, "").verdict == "optimal"  # nothing to do, nothing said
    # a list of lines, with blank lines and lower case, is the same plan
    assert classify_plan(TOWER2, GOAL2, ["", *OPTIMAL2.lower().splitlines(), ""]).verdict == "optimal"


def test_suboptimal_plan():
    v = classify_plan(TOWER2, GOAL2, SUBOPTIMAL2)
    assert (v.verdict, v.moves, v.optimal_moves) == ("suboptimal", 4, 3)


@pytest.mark.parametrize(("plan", "reason", "line"), [
    ("Pick the red block.", "under the blue block", 1),
    ("Place the blue block in the right area.", "holding nothing", 1),
    ("Pick the blue block.\nPick the red block.", "while holding the blue block", 2),
    ("Pick the blue block.\nPlace the blue block in the right area.\nPick the red block.\n"
     "Place the red block on the blue block.", "smaller blue block", 4),
    ("Pick the blue block.\nPlace the blue block in the middle area.", None, None),  # legal, but not the goal
    ("Pick the blue block.\nPlace the blue block in the middle area.\nPick the red block.\n"
     "Place the red block in the middle area.", "middle area is not empty", 4),
    ("Pick the yellow block.", "no yellow block", 1),
    ("Pick the blue block.\nPlace the red block in the right area.", "places the red block while holding the blue", 2),
    ("Pick the blue block.", "ends holding the blue block", None),
    (OPTIMAL2.rsplit("\n", 1)[0], "ends holding the blue block", None),
    (OPTIMAL2.replace("on the red block", "on the blue block"), "on itself", 6),
])
def test_invalid_plans(plan, reason, line):
    v = classify_plan(TOWER2, GOAL2, plan)
    assert v.verdict == "invalid" and v.moves is None
    if reason is None:
        assert "not the goal" in v.reason
    else:
        assert reason in v.reason
    assert v.line == line


def test_a_line_that_is_no_command_is_unparseable_not_invalid():
    v = classify_plan(TOWER2, GOAL2, "Move the blue block to the right.")
    assert (v.verdict, v.moves, v.line) == ("unparseable", None, 1)
    assert "not a pick or place command" in v.reason


def test_command_formats():
    assert parse_command("Pick the blue block.").block == 1
    assert parse_command("  2) place the GREEN block on the yellow block ").target == 4
    assert parse_command("- Place the red block in the left area").target == "left"
    assert parse_command("Place the red block in the top area.") is None
    assert parse_command("Pick the blue cube.") is None


def plans_file(path, records):
    path.write_text("\n".join(json.dumps(r) for r in records) + "\n")
    return path


def test_plans_command_prints_tables_iii_and_iv(tmp_path, capsys):
    records = []
    for i in range(5):
        records.append({"planner": "good", "id": i, "initial": TOWER2, "goal": GOAL2, "plan": OPTIMAL2,
                        "latency_s": 2.0 + i})
    records.append({"planner": "good", "initial": TOWER2, "goal": GOAL2, "plan": SUBOPTIMAL2, "latency_s": 4.0})
    for _ in range(3):
        records.append({"planner": "bad", "initial": TOWER3, "goal": GOAL3, "plan": "Stack them all on the right.",
                        "energy": {"totals": {"gpu": {"energy_j": {"value": 20.0}, "mean_power_w": {"value": 90.0}},
                                              "cpu": {"energy_j": {"value": 8.0}, "mean_power_w": {"value": 38.0}},
                                              "all": {"energy_j": {"value": 28.0}}},
                                   "utilization": {"gpu:0": {"value": 5.0}, "cpu:all": {"value": 6.0}}}})
    path = plans_file(tmp_path / "plans.jsonl", records)
    assert main(["plans", str(path), "--out", str(tmp_path / "out"), "--details", "--paper"]) == 0
    out = capsys.readouterr().out
    assert "| Metric | good | bad | GPT-5 (paper) |" in out and "| Plans | 6 | 3 | 50 | 50 | 50 |" in out
    # every cell names the plans behind it: k of n plans, the paper's 50 queries per model
    assert "| Optimal (%) | 83 [44, 97] (5/6) | 0 [0, 56] (0/3) | 84 (42/50) | 0 (0/50) | 0 (0/50) |" in out
    assert "| Invalid (%) | 0 [0, 39] (0/6) | 0 [0, 56] (0/3) |  |  |  |" in out
    assert "| Unparseable (%) | 0 [0, 39] (0/6) | 100 [44, 100] (3/3) |" in out
    # the paper's Invalid counts invalid and unparseable plans: it sits on their sum
    assert ("| Invalid + unparseable (%) | 0 [0, 39] (0/6) | 100 [44, 100] (3/3) | 16 (8/50) | 100 (50/50) | "
            "100 (50/50) |") in out
    assert "| Latency (s) | 4.00 (n=6) | -- | 63.1 (n=50) | 1.83 (n=50) | 0.22 (n=50) |" in out
    assert "| GPU energy (J) | -- | 20.0 (n=3) | -- | 193.6 (n=50) | 20.4 (n=50) |" in out
    assert "| Total energy (J) | -- | 28.0 (n=3) |" in out
    assert "bad: unparseable" in out and "not a pick or place command" in out
    verdicts = [json.loads(x) for x in (tmp_path / "out" / "plan_verdicts.jsonl").read_text().splitlines()]
    assert [v["verdict"] for v in verdicts].count("suboptimal") == 1
    for name in ("plans.md", "plans.tex", "plans.csv", "plan_cost.md", "plan_cost.tex", "plan_cost.csv"):
        assert (tmp_path / "out" / name).exists()


def test_plans_file_errors(tmp_path):
    with pytest.raises(PlanFileError, match=":2: not valid JSON"):
        load_plans([_broken(tmp_path)])
    with pytest.raises(PlanFileError, match="different blocks"):
        load_plans([plans_file(tmp_path / "b.jsonl", [{"planner": "x", "initial": TOWER2, "goal": GOAL3, "plan": ""}])])
    with pytest.raises(PlanFileError, match="no plans"):
        load_plans([plans_file(tmp_path / "c.jsonl", [])])


def _broken(tmp_path):
    p = tmp_path / "broken.jsonl"
    p.write_text(json.dumps({"planner": "x", "initial": TOWER2, "goal": GOAL2, "plan": ""}) + "\n{oops\n")
    return p
