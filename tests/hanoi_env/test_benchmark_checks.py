"""hanoi-bench checks every input, output and results file before the first episode (issue point 4).

Each case would otherwise run episodes (minutes with the defaults) and fail after them.
"""

import json

import pytest

from hanoi_env.benchmark.cli import main

QUICK = ["--no-progress", "--no-energy", "--no-progress-limit", "20", "--episodes", "1"]


def jsonl(folder):
    return sorted(p.name for p in folder.rglob("*.jsonl")) if folder.exists() else []


def error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    (line,) = [ln for ln in err.splitlines() if ln.startswith("hanoi-bench: error: ")]
    return line


@pytest.fixture
def hanoi3_file(tmp_path):
    out = tmp_path / "r"
    assert main(["run", "--agent", "random", "--setting", "hanoi3", "--out", str(out), *QUICK]) == 0
    return out


def test_multi_setting_run_finds_an_existing_file_of_its_second_setting_first(hanoi3_file, capsys):
    capsys.readouterr()
    assert main(["run", "--agent", "random", "--setting", "move,hanoi3", "--out", str(hanoi3_file), *QUICK]) == 2
    assert "random_hanoi3.jsonl exists; pass --resume" in error_line(capsys)
    assert jsonl(hanoi3_file) == ["random_hanoi3.jsonl"]  # move was not run


def test_multi_setting_resume_mismatch_of_the_second_setting_names_only_the_differing_keys(hanoi3_file, capsys):
    capsys.readouterr()
    argv = ["run", "--agent", "random", "--setting", "move,hanoi3", "--out", str(hanoi3_file), "--resume",
            "--no-progress", "--no-energy", "--no-progress-limit", "30", "--episodes", "1"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "cannot resume" in err and "random_hanoi3.jsonl" in err
    assert "env.no_progress_limit: file 20 vs this run 30" in err
    assert '"obs_mode"' not in err and "n_blocks" not in err  # not the whole env dict
    assert jsonl(hanoi3_file) == ["random_hanoi3.jsonl"]


def reproduce(tmp_path, *extra):
    return main(["reproduce", "--out", str(tmp_path / "docs" / "RESULTS.md"), "--results", str(tmp_path / "res"),
                 "--agents", "random", "--setting", "move", "--episodes", "1", "--idle-seconds", "0", "--no-progress",
                 "--no-energy", *map(str, extra)])


def test_reproduce_checks_training_files_before_running(tmp_path, capsys):
    bad = tmp_path / "train.json"
    bad.write_text(json.dumps({"format": "something-else"}))
    assert reproduce(tmp_path, "--training", f"nsm={bad}") == 2
    assert "energy-meter-run or energy-meter-window" in error_line(capsys)
    assert jsonl(tmp_path / "res") == [] and not (tmp_path / "docs").exists()
    assert reproduce(tmp_path, "--training", f"nsm={tmp_path / 'missing.json'}") == 2
    assert "cannot read energy-meter JSON" in error_line(capsys)
    assert jsonl(tmp_path / "res") == []


def test_reproduce_checks_plans_files_before_running(tmp_path, capsys):
    plans = tmp_path / "plans.jsonl"
    plans.write_text('{"planner": "x"}\n')
    assert reproduce(tmp_path, "--plans", plans) == 2
    assert "missing ['initial', 'goal', 'plan']" in error_line(capsys)
    assert jsonl(tmp_path / "res") == []


def test_reproduce_checks_its_outputs_and_results_before_running(tmp_path, capsys):
    (tmp_path / "docs" / "RESULTS.md").mkdir(parents=True)
    assert reproduce(tmp_path) == 2
    assert "is a folder" in error_line(capsys)
    (tmp_path / "docs" / "RESULTS.md").rmdir()
    (tmp_path / "res").mkdir()
    # a results file of another setup for the second of two agents
    assert main(["run", "--agent", "scripted", "--setting", "move", "--out", str(tmp_path / "res"), *QUICK,
                 "--seed", "5"]) == 0
    capsys.readouterr()
    assert main(["reproduce", "--out", str(tmp_path / "docs" / "RESULTS.md"), "--results", str(tmp_path / "res"),
                 "--agents", "random,scripted", "--setting", "move", "--episodes", "1", "--idle-seconds", "0",
                 "--no-progress", "--no-energy"]) == 2
    assert "cannot resume" in capsys.readouterr().err
    assert jsonl(tmp_path / "res") == ["scripted_move.jsonl"]  # random was not run
