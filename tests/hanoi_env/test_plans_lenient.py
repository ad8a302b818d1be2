"""Lenient plan parsing (issue 15, point 4): chat-model variants read, "unparseable" apart from "invalid"."""

import json

import pytest

from hanoi_env.benchmark.cli import main
from hanoi_env.benchmark.errors import PlanFileError
from hanoi_env.benchmark.plans.grading import classify_plan, evaluate, load_plans
from hanoi_env.benchmark.plans.parse import UnparseablePlanError, parse_plan

TOWER2 = {"left": [2, 1]}
GOAL2 = {"right": [2, 1]}

# what a chat model answers: a preamble, a code fence, bold step numbers, "pick up",
# "onto", "on top of", "into", and a closing sentence around the optimal 3-move plan
CHATTY = """Sure! Here is the plan to move the tower to the right area:
```text
**Step 1:** Pick up the blue block.
**Step 2:** Place the blue block into the middle area.
Step 3 - Pick the red block.
(4) Place the red block in the right area;
5. `Pick the blue block.`
6) Place the blue block on top of the red block.
```
This moves the whole tower to the right area in 3 moves."""


def test_strict_mode_reads_a_chatty_answer_as_unparseable():
    v = classify_plan(TOWER2, GOAL2, CHATTY)
    assert (v.verdict, v.moves, v.line) == ("unparseable", None, 1)
    assert "Sure! Here is the plan" in v.reason
    assert classify_plan(TOWER2, GOAL2, CHATTY, "strict") == v


def test_lenient_mode_reads_the_commands_of_a_chatty_answer():
    v = classify_plan(TOWER2, GOAL2, CHATTY, "lenient")
    assert (v.verdict, v.moves, v.optimal_moves) == ("optimal", 3, 3)
    commands = parse_plan(CHATTY, "lenient")
    assert [n for n, _ in commands] == [3, 4, 5, 6, 7, 8]  # line numbers of the original text
    assert commands[1][1].target == "middle" and commands[5][1].target == 2
    assert parse_plan("Place the green block onto the yellow block.", "lenient")[0][1].target == 4


def test_lenient_mode_still_judges_the_moves():
    # readable but illegal: red is under blue -> invalid, not unparseable
    v = classify_plan(TOWER2, GOAL2, "Plan:\n1. Pick the red block.\nDone.", "lenient")
    assert (v.verdict, v.line) == ("invalid", 2) and "under the blue block" in v.reason


@pytest.mark.parametrize(("plan", "line", "reason"), [
    ("Pick the blue block.\nThen think about it.\nPlace the blue block in the middle area.", 2, "between commands"),
    ("Move the tower to the right.\nThat is all.", 1, "no pick or place command"),
    ("```\nStack them all on the right.\n```", 2, "no pick or place command"),
])
def test_lenient_mode_unparseable(plan, line, reason):
    v = classify_plan(TOWER2, GOAL2, plan, "lenient")
    assert (v.verdict, v.line) == ("unparseable", line) and reason in v.reason
    with pytest.raises(UnparseablePlanError, match=reason):
        parse_plan(plan, "lenient")


def test_bad_parse_mode_names_the_valid_ones():
    with pytest.raises(ValueError, match=r"unknown parse mode 'loose'; valid modes are \['strict', 'lenient'\]"):
        parse_plan("Pick the blue block.", "loose")
    with pytest.raises(ValueError, match="valid modes"):
        evaluate([], "loose")


def _plans_file(path, records):
    path.write_text("\n".join(json.dumps(r) for r in records) + "\n")
    return path


def test_plans_command_parse_option_and_unparseable_row(tmp_path, capsys):
    records = [{"planner": "chat", "id": i, "initial": TOWER2, "goal": GOAL2, "plan": CHATTY} for i in range(3)]
    records.append({"planner": "chat", "id": 3, "initial": TOWER2, "goal": GOAL2,
                    "plan": "Pick the red block.\nPlace the red block in the right area."})  # illegal
    path = _plans_file(tmp_path / "plans.jsonl", records)
    assert main(["plans", str(path), "--out", str(tmp_path / "strict")]) == 0
    out = capsys.readouterr().out
    assert "| Invalid (%) | 25 [5, 70] (1/4) |" in out and "| Unparseable (%) | 75 [30, 95] (3/4) |" in out
    assert main(["plans", str(path), "--parse", "lenient", "--out", str(tmp_path / "lenient"), "--details"]) == 0
    out = capsys.readouterr().out
    assert "| Optimal (%) | 75 [30, 95] (3/4) |" in out and "| Unparseable (%) | 0 [0, 49] (0/4) |" in out
    assert "| Invalid (%) | 25 [5, 70] (1/4) |" in out
    verdicts = [json.loads(x) for x in (tmp_path / "lenient" / "plan_verdicts.jsonl").read_text().splitlines()]
    assert [v["verdict"] for v in verdicts] == ["optimal"] * 3 + ["invalid"]
    assert {v["parse"] for v in verdicts} == {"lenient"}
    with pytest.raises(SystemExit):  # argparse names the choices
        main(["plans", str(path), "--parse", "loose"])
    assert "choose from 'strict', 'lenient'" in capsys.readouterr().err


def test_unknown_plan_format_is_a_plans_file_error(tmp_path):
    path = _plans_file(tmp_path / "p.jsonl", [{"planner": "x", "initial": TOWER2, "goal": GOAL2, "plan": "",
                                                "plan_format": "json"}])
    with pytest.raises(PlanFileError,
                       match=r"unknown 'plan_format' \"json\"; valid formats are \['commands', 'pddl'\]"):
        load_plans([path])


def test_lenient_mode_reads_the_released_prompts_cube_commands():
    # the paper's released prompt asks for "pick the blue cube" / "place ... on top of the ... cube"
    released = "pick the blue cube\nplace the blue cube in the middle area\npick the red cube\n" \
               "place the red cube in the right area\npick the blue cube\nplace the blue cube on top of the red cube"
    assert classify_plan(TOWER2, GOAL2, released).verdict == "unparseable"
    v = classify_plan(TOWER2, GOAL2, released, parse="lenient")
    assert (v.verdict, v.moves) == ("optimal", 3)
    assert classify_plan(TOWER2, GOAL2, "pick the blue cubes", parse="lenient").verdict == "unparseable"


def test_error_rows_are_unparseable_with_the_error_as_reason(tmp_path):
    # vla-agent plan writes a row with an 'error' when the planner gave no usable answer
    path = _plans_file(tmp_path / "plans.jsonl", [
        {"planner": "api", "id": "q0", "initial": TOWER2, "goal": GOAL2, "plan": "", "error": "HTTP 429: slow down",
         "error_kind": "rate_limited", "latency_s": None},
        {"planner": "api", "id": "q1", "initial": TOWER2, "goal": GOAL2, "plan": "", "error": None}])
    v = evaluate(load_plans([path]))
    assert v[0]["verdict"] == "unparseable" and v[0]["reason"] == "no plan (rate_limited): HTTP 429: slow down"
    assert v[1]["verdict"] == "invalid"  # an empty answer without an error: no moves, the goal is not reached
    bad = _plans_file(tmp_path / "bad.jsonl", [{"planner": "api", "initial": TOWER2, "goal": GOAL2, "plan": "",
                                                 "error": 3}])
    with pytest.raises(PlanFileError, match="'error' must be a string or null"):
        load_plans([bad])


def test_a_plans_file_named_twice_counts_once_and_a_repeated_query_is_refused(tmp_path):
    row = {"planner": "p", "id": "q1", "initial": {"left": [2, 1], "middle": [], "right": []},
           "goal": {"left": [], "middle": [], "right": [2, 1]}, "plan": ""}
    path = tmp_path / "plans.jsonl"
    path.write_text(json.dumps(row) + "\n")
    assert len(load_plans([path, path])) == 1
    twice = tmp_path / "twice.jsonl"
    twice.write_text(json.dumps(row) + "\n" + json.dumps(row) + "\n")
    with pytest.raises(PlanFileError, match="answers query 'q1' a second time"):
        load_plans([twice])
