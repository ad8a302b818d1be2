"""hanoi-bench: report reads only results files, duplicate agent names, demo start frames, Ray
timeout, and the smaller points of the issue (points 9, 8, 7, 6 and "Smaller")."""

import json
import time
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from hanoi_env.benchmark import agents as agents_module
from hanoi_env.benchmark.agents import installed_agents, resolve_agent
from hanoi_env.benchmark.cli import build_parser, main
from hanoi_env.benchmark.errors import UnknownAgentError, UsageError
from hanoi_env.benchmark.settings import episode_specs

QUICK = ["--no-progress", "--no-energy", "--no-progress-limit", "20", "--episodes", "1"]
TOWER2 = {"left": [3, 1], "middle": [], "right": []}
GOAL2 = {"left": [], "middle": [], "right": [3, 1]}


def error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    (line,) = [ln for ln in err.splitlines() if ln.startswith("hanoi-bench: error: ")]
    return line


# -- point 9: report DIR reads only results files ------------------------------------------------


def test_report_of_a_folder_skips_other_jsonl_files_with_a_note(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["run", "--agent", "random", "--setting", "move", "--out", str(out), *QUICK]) == 0
    plans = tmp_path / "plans.jsonl"
    plans.write_text(json.dumps({"planner": "p", "initial": TOWER2, "goal": GOAL2,
                                 "plan": "Pick the red block."}) + "\n")
    assert main(["plans", str(plans), "--out", str(out)]) == 0  # writes out/plan_verdicts.jsonl
    (out / "notes.jsonl").write_text("not json\n")
    capsys.readouterr()
    assert main(["report", str(out), "--out", str(tmp_path / "rep"), "--no-plots"]) == 0
    captured = capsys.readouterr()
    assert "| Individual Move | Episodes | 1 |" in captured.out
    assert f"note: {out / 'plan_verdicts.jsonl'}: not a hanoi-bench-results file" in captured.err
    assert "notes.jsonl: not a hanoi-bench-results file (first line is not JSON); skipped" in captured.err
    assert "plan_verdicts.jsonl" in (tmp_path / "rep" / "report.md").read_text()
    # a folder with no results file at all is still an error, naming what it skipped
    (out / "random_move.jsonl").unlink()
    assert main(["report", str(out), "--out", str(tmp_path / "rep2")]) == 2
    assert "no results files" in error_line(capsys)
    # a file named explicitly is read, and its problem reported
    assert main(["report", str(out / "plan_verdicts.jsonl"), "--out", str(tmp_path / "rep3")]) == 2
    assert "not a hanoi-bench-results file" in error_line(capsys)


# -- point 8: an entry point named like a built-in agent ------------------------------------------


class Impostor:
    cameras = ()

    def reset(self, observation, info):
        pass

    def act(self, observation):
        return np.ones(7)


def fake_entry_points(monkeypatch, *extra):
    real = agents_module.metadata.entry_points

    def entry_points(**kw):
        fakes = [SimpleNamespace(name=n, value=v, dist=SimpleNamespace(name=d, version="6.6.6")) for n, v, d in extra]
        return [*fakes, *real(**kw)]  # listed first: the order must not decide

    monkeypatch.setattr(agents_module.metadata, "entry_points", entry_points)


def test_a_third_party_agent_named_like_a_builtin_does_not_replace_it(monkeypatch, capsys):
    fake_entry_points(monkeypatch, ("random", f"{__name__}:Impostor", "evil-agents"))
    agents = installed_agents()
    assert agents["random"].target == "hanoi_env.benchmark.agents:RandomAgent"
    assert agents["evil-agents/random"].target == f"{__name__}:Impostor"
    assert resolve_agent("random").target == "hanoi_env.benchmark.agents:RandomAgent"
    assert resolve_agent("evil-agents/random").target == f"{__name__}:Impostor"
    assert main(["agents"]) == 0
    out = capsys.readouterr().out
    assert "note: evil-agents/random also register(s) 'random'; the built-in keeps the name" in out
    assert "run it as 'evil-agents/random'" in out
    assert main(["agents", "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert rows["random"]["note"] and rows["evil-agents/random"]["package"] == "evil-agents 6.6.6"


def test_two_packages_claiming_one_new_name_must_be_qualified(monkeypatch):
    fake_entry_points(monkeypatch, ("nsm-x", f"{__name__}:Impostor", "pkg-a"),
                      ("nsm-x", f"{__name__}:Impostor", "pkg-b"))
    agents = installed_agents()
    assert "nsm-x" not in agents and {"pkg-a/nsm-x", "pkg-b/nsm-x"} <= set(agents)
    with pytest.raises(UnknownAgentError, match=r"registered by several packages.*pkg-a/nsm-x, pkg-b/nsm-x"):
        resolve_agent("nsm-x")


# -- point 7: demo's start frames show the episode's scene ------------------------------------------


def test_save_start_frames_shows_the_first_episodes_start_configuration(tmp_path):
    import gymnasium as gym

    from hanoi_env.benchmark.workflows import save_start_frames

    agentview, wrist = save_start_frames(tmp_path, "move", 0)
    (spec,) = episode_specs("move", "tower", 1, 0)
    assert spec.initial["left"] == [4, 3, 2]  # paper protocol: 3 of 4 blocks, not the env's default 1-3
    env = gym.make("HanoiRobosuite-v0", n_blocks=3, task="move")
    try:
        expected, _ = env.reset(seed=spec.seed, options=spec.reset_options())
        default, _ = env.reset(seed=spec.seed)
    finally:
        env.close()
    saved = cv2.cvtColor(cv2.imread(str(agentview)), cv2.COLOR_BGR2RGB)
    assert np.abs(saved.astype(int) - expected["agentview_image"].astype(int)).mean() < 1.0
    assert np.abs(saved.astype(int) - default["agentview_image"].astype(int)).mean() > 1.0
    assert wrist.exists()


# -- point 6: an unreachable Ray address fails within the connect timeout ---------------------------


def test_unreachable_ray_address_fails_within_the_timeout(tmp_path, capsys):
    t0 = time.monotonic()
    assert main(["run", "--agent", "random", "--setting", "move", "--out", str(tmp_path / "r"), *QUICK,
                 "--ray", "127.0.0.1:1", "--ray-timeout", "2"]) == 2
    assert time.monotonic() - t0 < 20
    line = error_line(capsys)
    assert "cannot connect to Ray at '127.0.0.1:1' within 2 s" in line and "--ray local" in line
    assert not list((tmp_path / "r").glob("*.jsonl"))
    with pytest.raises(SystemExit):
        main(["run", "--agent", "random", "--setting", "move", "--ray", "auto", "--ray-timeout", "0"])
    assert "--ray-timeout" in capsys.readouterr().err
    assert build_parser().parse_args(["run", "--agent", "a", "--setting", "move"]).ray_timeout == 30


def test_ray_executor_bounds_its_connect_wait():
    pytest.importorskip("ray")
    from hanoi_env.benchmark.run.parallel import RayExecutor

    t0 = time.monotonic()
    with pytest.raises(UsageError, match="within 1 s"), RayExecutor(None, "ray://127.0.0.1:1", connect_timeout_s=1):
        pass
    assert time.monotonic() - t0 < 20


# -- smaller points ---------------------------------------------------------------------------


def test_plans_details_of_an_invalid_plan_print_no_none(tmp_path, capsys):
    plans = tmp_path / "plans.jsonl"
    good = ("Pick the blue block.\nPlace the blue block in the middle area.\nPick the green block.\n"
            "Place the green block in the right area.\nPick the blue block.\nPlace the blue block on the green block.")
    plans.write_text("".join(json.dumps({"planner": "p", "initial": TOWER2, "goal": GOAL2, "plan": plan}) + "\n"
                             for plan in ("Pick the blue block.", good)))
    assert main(["plans", str(plans), "--details"]) == 0
    out = capsys.readouterr().out
    assert "None of" not in out
    assert f"{plans}:1: p: invalid (ends holding the blue block); the optimal plan has 3 moves" in out
    assert f"{plans}:2: p: optimal, 3 of 3 moves" in out


def test_integer_errors_say_it_once(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--agent", "random", "--setting", "move", "--episodes", "0"])
    err = capsys.readouterr().err
    assert "--episodes: expected an integer >= 1, got 0" in err and "at least" not in err


def test_demo_without_idle_baseline_does_not_claim_to_measure_it(tmp_path, capsys):
    pytest.importorskip("energy_meter")
    assert main(["demo", "--out", str(tmp_path / "d"), "--agent", "random", "--setting", "move", "--episodes", "1",
                 "--video", "0", "--idle-seconds", "0", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "measuring idle power" not in out and "no idle baseline (--idle-seconds 0)" in out


def test_reproduce_keeps_its_results_beside_its_report(monkeypatch, tmp_path):
    seen = {}

    def fake(out_md, *, results_dir, **kw):
        seen["results"] = results_dir

    monkeypatch.setattr("hanoi_env.benchmark.workflows.reproduce", fake)
    assert main(["reproduce", "--no-energy"]) == 0
    assert str(seen["results"]) == "docs/results"  # what `make reproduce` passes
    assert main(["reproduce", "--out", str(tmp_path / "R.md")]) == 0
    assert seen["results"] == tmp_path / "results"
    assert main(["reproduce", "--results", str(tmp_path / "x")]) == 0
    assert seen["results"] == tmp_path / "x"
