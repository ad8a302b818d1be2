"""hanoi-bench CLI: listing commands, and bad input giving a clear message and exit status 2."""

import json
import shutil
import subprocess
import sys

import pytest

from hanoi_env.benchmark.cli import main
from hanoi_env.benchmark.results import read_results

QUICK = ["--no-progress", "--no-energy", "--no-progress-limit", "30"]


def test_console_script_is_installed():
    exe = shutil.which("hanoi-bench") or str(__import__("pathlib").Path(sys.executable).parent / "hanoi-bench")
    out = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "report" in out.stdout and "reproduce" in out.stdout


def test_agents_and_settings_listings(capsys):
    assert main(["agents"]) == 0
    out = capsys.readouterr().out
    assert "scripted" in out and "privileged" in out and "random" in out and "ready" in out
    assert main(["agents", "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert rows["scripted"]["privileged"] is True and rows["random"]["cameras"] == []
    assert main(["settings"]) == 0
    out = capsys.readouterr().out
    assert "hanoi4" in out and "30 sub-tasks" in out and "14 sub-tasks" in out


def test_unknown_agent_lists_installed_agents(tmp_path, capsys):
    assert main(["run", "--agent", "vla-e2e-typo", "--setting", "move", "--out", str(tmp_path), *QUICK]) == 2
    err = capsys.readouterr().err
    assert "unknown agent 'vla-e2e-typo'" in err and "random, scripted" in err
    assert not any(tmp_path.iterdir())  # nothing written


def test_unknown_setting(tmp_path, capsys):
    assert main(["run", "--agent", "random", "--setting", "hanoi3,hanoi9", "--out", str(tmp_path), *QUICK]) == 2
    assert "unknown setting 'hanoi9'" in capsys.readouterr().err


def test_bad_values(tmp_path, capsys):
    assert main(["run", "--agent", "random", "--agent-opt", "no-equals", "--setting", "move",
                 "--out", str(tmp_path), *QUICK]) == 2
    assert "KEY=VALUE" in capsys.readouterr().err
    assert main(["run", "--agent", "random", "--agent-opt", "seed=\"x\"", "--setting", "move",
                 "--out", str(tmp_path), *QUICK]) == 2
    assert "seed must be an integer" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["run", "--agent", "random", "--setting", "move", "--episodes", "0"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        main(["run", "--agent", "random", "--setting", "move", "--resume", "--overwrite"])
    assert exc.value.code == 2
    for bad in ("-3", "nan", "soon"):
        with pytest.raises(SystemExit) as exc:
            main(["run", "--agent", "random", "--setting", "move", "--idle-seconds", bad])
        assert exc.value.code == 2
    assert "--idle-seconds: expected a" in capsys.readouterr().err


def test_existing_results_need_resume_and_mixups_are_refused(tmp_path, capsys):
    out = tmp_path / "r"
    base = ["run", "--agent", "random", "--setting", "move", "--episodes", "2", "--out", str(out), *QUICK]
    assert main(base) == 0
    capsys.readouterr()
    assert main(base) == 2
    assert "--resume" in capsys.readouterr().err
    # the same file, resumed with other seeds
    assert main([*base, "--resume", "--seed", "7"]) == 2
    err = capsys.readouterr().err
    assert "cannot resume" in err and "seeds" in err
    # a file of another setting under this setting's name (a copy gone wrong)
    shutil.copy(out / "random_move.jsonl", out / "random_hanoi3.jsonl")
    assert main(["run", "--agent", "random", "--setting", "hanoi3", "--episodes", "2", "--out", str(out),
                 "--resume", *QUICK]) == 2
    err = capsys.readouterr().err
    assert "setting" in err and "move" in err and "hanoi3" in err
    # a results file from another format version
    lines = (out / "random_move.jsonl").read_text().splitlines()
    header = json.loads(lines[0]) | {"version": 99, "hanoi_env_version": "9.9.9"}
    (out / "random_move.jsonl").write_text("\n".join([json.dumps(header), *lines[1:]]) + "\n")
    assert main([*base, "--resume"]) == 2
    err = capsys.readouterr().err
    assert "version 99" in err and "9.9.9" in err
    assert main(["report", str(out / "random_move.jsonl"), "--out", str(tmp_path / "rep")]) == 2
    assert "version 99" in capsys.readouterr().err
    assert len(read_results(out / "random_hanoi3.jsonl").episodes) == 2  # nothing was touched


def test_report_and_plans_reject_other_files(tmp_path, capsys):
    other = tmp_path / "energy.json"
    other.write_text(json.dumps({"format": "energy-meter-run", "version": 1}))
    assert main(["report", str(other), "--out", str(tmp_path / "rep")]) == 2
    assert "not a hanoi-bench-results file" in capsys.readouterr().err
    assert main(["report", str(tmp_path / "missing.jsonl"), "--out", str(tmp_path / "rep")]) == 2
    assert "cannot read" in capsys.readouterr().err
    plans = tmp_path / "plans.jsonl"
    plans.write_text('{"planner": "x", "initial": {"left": [2, 1]}, "goal": {"right": [2, 1]}}\n')
    assert main(["plans", str(plans)]) == 2
    assert "missing ['plan']" in capsys.readouterr().err
    plans.write_text('{"planner": "x", "initial": {"left": [1, 2]}, "goal": {"right": [2, 1]}, "plan": ""}\n')
    assert main(["plans", str(plans)]) == 2
    assert "bad initial/goal" in capsys.readouterr().err


def test_run_prints_table_rows(tmp_path, capsys):
    assert main(["run", "--agent", "random", "--setting", "move", "--episodes", "1", "--out", str(tmp_path),
                 *QUICK]) == 0
    out = capsys.readouterr().out
    assert "| Individual Move | Episodes | 1 |" in out and "| Success (%) | 0.0 [0.0, 79.3] |" in out
