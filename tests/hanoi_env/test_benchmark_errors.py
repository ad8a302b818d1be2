"""hanoi-bench never hides a failed run and answers bad input with one clear line (issue 12, points 3 and 5).

Runs here are on the ``move`` setting with agents that read no camera and fail at once (or
``--max-steps`` cuts them), so each takes about a second.
"""

import json

import numpy as np
import pytest

from hanoi_env.benchmark.cli import main
from hanoi_env.benchmark.errors import ResultsFormatError
from hanoi_env.benchmark.protocols import get_protocol
from hanoi_env.benchmark.results import ResultsWriter, make_header, read_results
from hanoi_env.benchmark.settings import episode_specs

TOWER2 = {"left": [3, 1], "middle": [], "right": []}
GOAL2 = {"left": [], "middle": [], "right": [3, 1]}
PLAN2 = "Pick the red block.\nPlace the red block in the middle area.\n"


def run(*args):
    return main(["run", "--no-progress", "--no-energy", "--setting", "move", *map(str, args)])


# -- agents used by these tests (loaded as test_benchmark_errors:Name) ---------------------------


class FailsOnReset:
    cameras = ()

    def reset(self, observation, info):
        raise ValueError("weights not found")

    def act(self, observation):
        return np.zeros(7)


class FailsOnFirstEpisode:
    """An agent error in episode 0 only; episode 1 runs until ``--max-steps``."""

    cameras = ()

    def reset(self, observation, info):
        if info["episode_seed"] == 0:
            raise RuntimeError("first episode breaks")

    def act(self, observation):
        return np.zeros(7)


class FailsInInit:
    cameras = ()

    def __init__(self):
        raise RuntimeError("no GPU here")

    def reset(self, observation, info):
        pass

    def act(self, observation):
        return np.zeros(7)


# -- point 3: a run where every episode ended in agent_error ------------------------------------


def test_run_where_every_episode_failed_exits_1_with_counts_and_first_error(tmp_path, capsys):
    out = tmp_path / "r"
    assert run("--agent", f"{__name__}:FailsOnReset", "--episodes", 2, "--out", out) == 1
    err = capsys.readouterr().err
    assert "2 episodes (2 new), 0 successes; terminations: agent_error 2" in err
    assert "first agent error: ValueError: weights not found" in err
    assert "all 2 new episode(s) ended in agent_error" in err
    assert len(read_results(out / f"{__name__}-FailsOnReset_move.jsonl").episodes) == 2  # rows kept
    # resuming a complete file runs nothing new: not a failed run
    assert run("--agent", f"{__name__}:FailsOnReset", "--episodes", 2, "--out", out, "--resume") == 0


def test_run_with_some_agent_errors_exits_0_and_prints_counts(tmp_path, capsys):
    assert run("--agent", f"{__name__}:FailsOnFirstEpisode", "--episodes", 2, "--out", tmp_path / "r",
               "--max-steps", 5) == 0
    err = capsys.readouterr().err
    assert "2 episodes (2 new), 0 successes; terminations: agent_error 1, time_limit 1" in err
    assert "first agent error: RuntimeError: first episode breaks" in err


def test_run_help_documents_exit_status_1(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    assert "1    `run` ran episodes and every new one ended in agent_error" in capsys.readouterr().out


# -- point 5: clear errors, exit 2, one line ------------------------------------------------------


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.startswith("hanoi-bench: error: ")]
    assert len(lines) == 1, err
    return lines[0]


def test_agent_whose_init_raises_is_a_clear_error(tmp_path, capsys):
    assert run("--agent", f"{__name__}:FailsInInit", "--episodes", 1, "--out", tmp_path / "r") == 2
    line = one_line_error(capsys)
    assert f"{__name__}:FailsInInit" in line and "RuntimeError: no GPU here" in line
    assert not list((tmp_path / "r").glob("*.jsonl"))  # nothing ran: no results file left


@pytest.mark.parametrize("command", ["run", "report", "plans"])
def test_out_that_is_an_existing_file(tmp_path, capsys, command):
    file = tmp_path / "taken"
    file.write_text("not a folder\n")
    plans = tmp_path / "plans.jsonl"
    plans.write_text(json.dumps({"planner": "p", "initial": TOWER2, "goal": GOAL2, "plan": PLAN2}) + "\n")
    argv = {"run": ["run", "--agent", "random", "--setting", "move", "--episodes", "1", "--no-energy"],
            "report": ["report", str(tmp_path)], "plans": ["plans", str(plans)]}[command]
    assert main([*argv, "--out", str(file)]) == 2
    line = one_line_error(capsys)
    assert f"--out {file} is an existing file" in line
    assert main([*argv, "--out", str(file / "sub")]) == 2  # inside a file
    assert "an existing file" in one_line_error(capsys)


@pytest.mark.parametrize(("extra", "field"), [
    ({"latency_s": "fast"}, "'latency_s' must be a finite number"),
    ({"latency_s": float("nan")}, "'latency_s' must be a finite number"),
    ({"latency_s": -1}, "'latency_s' must be a finite number"),
    ({"planner": ["a"]}, "'planner' must be a non-empty string"),
    ({"energy": {"totals": "bad"}}, "'energy.totals' must be an object"),
    ({"energy": {"totals": {"gpu": {"energy_j": {"value": "x"}}}}}, "energy.totals.gpu.energy_j.value must be"),
    ({"energy": {"utilization": {"gpu:0": 5}}}, "'energy.utilization.gpu:0' must be an object"),
])
def test_plans_rows_with_bad_fields_are_clear_errors(tmp_path, capsys, extra, field):
    plans = tmp_path / "plans.jsonl"
    good = {"planner": "p", "initial": TOWER2, "goal": GOAL2, "plan": PLAN2}
    plans.write_text(json.dumps(good) + "\n" + json.dumps({**good, **extra}) + "\n")  # json writes NaN as NaN
    assert main(["plans", str(plans)]) == 2
    line = one_line_error(capsys)
    assert f"{plans}:2:" in line and field in line


def results_file(path, rows):
    specs = episode_specs("move", "tower", 2, 0)
    header = make_header(
        agent={"name": "random", "target": "x:random", "options": {}, "distribution": None, "label": "random",
               "privileged": False, "cameras": [], "planner_guided": False},
        setting={"name": "move", "start": "tower"}, key="move", env={"obs_mode": "rgb"},
        limits={"max_steps": None, "max_seconds": None}, base_seed=0, specs=specs,
        protocol=get_protocol("paper").to_dict(),
    )
    with ResultsWriter(path, header):
        pass
    with open(path, "a") as f:
        for r in rows:
            f.write(json.dumps(r) + "\n")  # hand-edited: may hold NaN
    return path


def row(i, **changes):
    return {"type": "episode", "episode": i, "seed": i, "success": False, "subtasks_completed": 1,
            "subtasks_total": 2, "advancement": 0.5, "termination": "no_progress", "steps": 750,
            "wall_time_s": 3.0, "agent_time_s": 1.0, **changes}


@pytest.mark.parametrize(("changes", "field"), [
    ({"success": "yes"}, "field 'success' must be true or false"),
    ({"advancement": float("nan")}, "field 'advancement' is NaN"),
    ({"wall_time_s": float("inf")}, "field 'wall_time_s' is NaN or infinite"),
    ({"wall_time_s": "3 s"}, "field 'wall_time_s' must be a number"),
    ({"steps": 1.5}, "field 'steps' must be an integer"),
    ({"termination": "crashed"}, "field 'termination' must be one of"),
    ({"energy": {"totals": {"all": {"energy_j": {"value": float("nan")}}}}},
     "'energy.totals.all.energy_j.value' is NaN"),
])
def test_hand_edited_results_rows_are_validated_on_read(tmp_path, capsys, changes, field):
    path = results_file(tmp_path / "random_move.jsonl", [row(0), row(1, **changes)])
    with pytest.raises(ResultsFormatError, match=f"{path}:3: episode 1: "):
        read_results(path)
    assert main(["report", str(path), "--out", str(tmp_path / "rep"), "--no-plots"]) == 2
    line = one_line_error(capsys)
    assert f"{path}:3:" in line and field in line


def test_valid_hand_written_rows_still_read(tmp_path):
    path = results_file(tmp_path / "random_move.jsonl", [row(0), row(1, success=True, termination="success",
                                                                     advancement=1, agent_time_s=None)])
    assert [r["episode"] for r in read_results(path).episodes] == [0, 1]
