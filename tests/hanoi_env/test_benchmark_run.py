"""hanoi-bench run: the episode loop on real envs, results columns, reports, agent handling.

Harness tests keep episodes short: the privileged scripted agent without cameras,
``--max-steps`` cuts on the long settings, a low ``--no-progress-limit`` for the random
agent, 64-pixel cameras where images are needed.
"""

import importlib.util
import itertools
import json
import sys
from typing import ClassVar

import cv2
import numpy as np
import pytest

from hanoi_env.benchmark.agents import ScriptedAgent
from hanoi_env.benchmark.cli import main
from hanoi_env.benchmark.results import read_results
from hanoi_env.benchmark.settings import episode_specs
from hanoi_env.expert import ScriptedExpert
from hanoi_env.task import Configuration, solve

ROW_KEYS = {"type", "episode", "seed", "initial", "goal", "start", "optimal_moves", "success", "subtasks_completed",
            "subtasks_total", "advancement", "termination", "violation", "error", "steps", "sim_time_s",
            "wall_time_s", "agent_time_s", "final_state", "video", "worker", "finished_at", "energy"}
FORBIDDEN_INFO = {"success", "subtasks_completed", "subtasks_total", "advancement", "current_command",
                  "violation", "symbolic_state", "steps_since_progress", "termination"}


def run(*args):
    return main(["run", "--no-progress", "--idle-seconds", "0.2", *map(str, args)])


# -- agents used by these tests (loaded as test_benchmark_run:Name) ---------------------------


class ProbeAgent:
    """Reads the agentview camera only; records what it is given."""

    cameras = ("agentview_image",)
    seen: ClassVar[list] = []

    def reset(self, observation, info):
        ProbeAgent.seen.append(("reset", sorted(observation), sorted(info)))

    def act(self, observation):
        ProbeAgent.seen.append(("act", sorted(observation), observation["agentview_image"].shape))
        return np.zeros(7, np.float32)


class GuidedScripted(ScriptedAgent):
    """The scripted expert as a planner-guided agent: logs each command and the expert's phase."""

    planner_guided = True
    label = "guided-scripted"
    log: ClassVar[list] = []

    def reset(self, observation, info):
        super().reset(observation, info)
        GuidedScripted.log.append([])

    def act(self, observation, command):
        action = super().act(observation)
        ann = self._expert.annotation
        GuidedScripted.log[-1].append((command, ann.phase if ann else None, ann.kind if ann else None))
        return action


class Crashes:
    cameras = ()

    def reset(self, observation, info):
        self.t = 0

    def act(self, observation):
        self.t += 1
        if self.t == 3:
            raise RuntimeError("boom at step 3")
        return np.zeros(7)


class WrongShape:
    cameras = ()

    def reset(self, observation, info):
        pass

    def act(self, observation):
        return np.zeros(6)


class CrashesOnReset:
    cameras = ()

    def reset(self, observation, info):
        raise ValueError("cannot load weights")

    def act(self, observation):
        return np.zeros(7)


# -- tests --------------------------------------------------------------------------------------


def test_scripted_and_random_on_every_setting_give_results_and_reports(tmp_path):
    out = tmp_path / "results"
    # every unperturbed setting (the perturbed ones: test_perturbations)
    assert run("--agent", "scripted", "--setting", "standard,large", "--episodes", 2, "--out", out,
               "--max-steps", 600) == 0
    assert run("--agent", "random", "--setting", "standard,large", "--episodes", 2, "--out", out,
               "--no-progress-limit", 150) == 0
    for agent in ("scripted", "random"):
        for setting, total in (("move", 2), ("hanoi3", 14), ("hanoi4", 30), ("hanoi5", 62), ("hanoi6", 126),
                               ("hanoi7", 254)):
            rf = read_results(out / f"{agent}_{setting}.jsonl")
            assert rf.header["agent"]["name"] == agent and rf.header["setting"]["name"] == setting
            assert rf.header["seeds"] == [0, 1] and rf.complete
            assert [s["status"] for s in rf.segments] == ["completed"]
            for r in rf.episodes:
                assert set(r) >= ROW_KEYS, ROW_KEYS - set(r)
                assert r["subtasks_total"] == total and r["advancement"] == r["subtasks_completed"] / total
                if agent == "random":
                    assert r["termination"] == "no_progress" and r["steps"] == 150 and not r["success"]
                elif setting == "move":
                    assert r["success"] and r["termination"] == "success" and r["advancement"] == 1.0
                else:
                    assert r["termination"] == "time_limit" and r["steps"] == 600 and r["subtasks_completed"] >= 1
    assert read_results(out / "scripted_hanoi3.jsonl").header["env"]["obs_mode"] == "state"
    assert read_results(out / "random_hanoi3.jsonl").header["env"]["obs_mode"] == "rgb"

    rep = tmp_path / "report"
    assert main(["report", str(out), "--out", str(rep), "--paper"]) == 0
    md = (rep / "table2.md").read_text()
    header = next(line for line in md.splitlines() if line.startswith("| Setting"))
    assert header.split("|")[1:-1] == [" Setting ", " Metric ", " random ", " scripted (privileged) ",
                                       " E2E-VLA (paper) ", " PG-VLA (paper) ", " NSM (paper) "]
    for title in ("All settings", "Individual Move", "3-Block Hanoi", "4-Block Hanoi", "5-Block Hanoi"):
        assert f"| {title} |" in md
    for metric in ("Success (%)", "Advancement (%)", "Duration (s)", "Episode energy (kJ)", "GPU power (W)",
                   "CPU power (W)", "Total power (W)"):
        assert f"| {metric} |" in md
    assert "| Individual Move | Episodes | 2 | 2 |" in md
    assert "| Success (%) | 100.0 [34.2, 100.0] |" not in md  # random column comes first
    assert "no-progress limit 150 steps" in md and "episodes cut at 600 steps" in md
    csv = (rep / "table2.csv").read_text().splitlines()
    assert csv[0] == "agent,privileged,setting,seed_set,metric,unit,value,ci_low,ci_high,n,provenance,run_share"
    assert any(line.startswith("scripted (privileged),True,move,dev,success_rate,fraction,1.0,") for line in csv)
    tex = (rep / "table2.tex").read_text()
    assert r"\begin{tabular}{l l r r r r r}" in tex and r"\multirow{8}{*}{3-Block Hanoi}" in tex
    terms = (rep / "terminations.md").read_text()
    assert "| random | hanoi3 | dev | 2 | 0 | 0 | 2 | 0 | 0 |" in terms
    # power traces need energy-meter's samples; hanoi-env alone (the CI matrix) has none
    traces = ("power_traces.png",) if importlib.util.find_spec("energy_meter") else ()
    for png in ("advancement_hist.png", "success_vs_blocks.png", *traces):
        assert (rep / png).stat().st_size > 1000
    assert "![advancement_hist](advancement_hist.png)" in (rep / "report.md").read_text()


def test_agents_get_identical_initial_states_and_only_their_observations(tmp_path):
    ProbeAgent.seen = []
    out = tmp_path / "r"
    common = ["--setting", "hanoi3", "--start", "random", "--episodes", 2, "--seed", 40, "--out", out,
              "--max-steps", 3, "--no-energy", "--camera-size", 64]
    assert run("--agent", "scripted", *common) == 0
    assert run("--agent", "random", *common) == 0
    assert run("--agent", f"{__name__}:ProbeAgent", *common) == 0
    files = {"scripted": "scripted_hanoi3-random.jsonl", "random": "random_hanoi3-random.jsonl",
             "probe": f"{__name__}-ProbeAgent_hanoi3-random.jsonl"}
    starts = {a: [(r["seed"], r["initial"], r["goal"], r["start"]) for r in read_results(out / f).episodes]
              for a, f in files.items()}
    assert starts["scripted"] == starts["random"] == starts["probe"]
    assert starts["scripted"][0][1] != starts["scripted"][1][1] or starts["scripted"][0][3] != starts["scripted"][1][3]
    specs = episode_specs("hanoi3", "random", 2, 40)
    assert [s[1] for s in starts["random"]] == [s.initial for s in specs]
    # the probe saw only the keys it declared, at the size asked, and no detector info
    resets = [s for s in ProbeAgent.seen if s[0] == "reset"]
    acts = [s for s in ProbeAgent.seen if s[0] == "act"]
    assert len(resets) == 2 and len(acts) == 6
    assert all(r[1] == ["agentview_image", "state"] for r in resets)
    assert all(a[1] == ["agentview_image", "state"] and a[2] == (64, 64, 3) for a in acts)
    info_keys = set(resets[0][2])
    # the task statement only: the start configuration is for privileged agents (they read the simulator)
    assert info_keys == {"task", "prompt", "blocks", "goal", "episode_seed"} and not info_keys & FORBIDDEN_INFO


def test_planner_guided_agent_gets_the_next_command_only_after_detection(tmp_path):
    GuidedScripted.log = []
    out = tmp_path / "r"
    assert run("--agent", f"{__name__}:GuidedScripted", "--setting", "hanoi3", "--episodes", 1,
               "--out", out, "--no-energy") == 0
    (row,) = read_results(out / f"{__name__}-GuidedScripted_hanoi3.jsonl").episodes
    assert row["success"], row
    spec = episode_specs("hanoi3", "tower", 1)[0]
    plan = solve(Configuration.from_mapping(spec.initial), Configuration.from_mapping(spec.goal))
    expected = [c for m in plan for c in (m.pick_command(), m.place_command())]
    assert row["commands"] == [*expected, None]
    (log,) = GuidedScripted.log
    runs = [c for i, (c, _, _) in enumerate(log) if i == 0 or log[i - 1][0] != c]
    assert runs == expected  # each command given once, for a stretch of steps, in plan order
    # the command switches only once the detector has seen the current sub-task done:
    # to a place command while the expert grips/lifts (pick detected), to the next pick
    # after the release (place detected), never during approach phases
    for (prev, _, _), (cmd, phase, kind) in itertools.pairwise(log):
        if cmd != prev:
            assert (cmd.startswith("Place") and kind == "pick" and phase in ("close", "lift")) or (
                cmd.startswith("Pick") and kind == "place" and phase in ("release", "retract")), (prev, cmd, phase)


def test_agent_errors_end_the_episode_and_the_run_goes_on(tmp_path):
    out = tmp_path / "r"
    for agent in ("Crashes", "WrongShape", "CrashesOnReset"):
        assert run("--agent", f"{__name__}:{agent}", "--setting", "move", "--episodes", 2, "--out", out,
                   "--no-energy", "--max-steps", 20) == 1  # every episode ended in agent_error
    rows = {a: read_results(out / f"{__name__}-{a}_move.jsonl").episodes
            for a in ("Crashes", "WrongShape", "CrashesOnReset")}
    for a, rs in rows.items():
        assert len(rs) == 2 and all(r["termination"] == "agent_error" and not r["success"] for r in rs), a
    assert rows["Crashes"][0]["steps"] == 2 and "RuntimeError: boom at step 3" in rows["Crashes"][0]["error"]["message"]
    assert "in act" in rows["Crashes"][0]["error"]["traceback"]
    assert "shape (6,)" in rows["WrongShape"][1]["error"]["message"] and rows["WrongShape"][1]["steps"] == 0
    assert "cannot load weights" in rows["CrashesOnReset"][0]["error"]["message"]


def test_wall_time_limit(tmp_path):
    out = tmp_path / "r"
    assert run("--agent", "scripted", "--setting", "hanoi3", "--episodes", 1, "--out", out, "--no-energy",
               "--max-seconds", 0.5) == 0
    (r,) = read_results(out / "scripted_hanoi3.jsonl").episodes
    assert r["termination"] == "time_limit" and 0.5 <= r["wall_time_s"] < 3 and 0 < r["steps"] < 1000


def test_without_energy_meter_rows_say_why(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "energy_meter", None)  # import energy_meter -> ImportError
    out = tmp_path / "r"
    assert run("--agent", "random", "--setting", "move", "--episodes", 1, "--out", out, "--no-progress-limit", 20) == 0
    rf = read_results(out / "random_move.jsonl")
    energy = rf.episodes[0]["energy"]
    assert energy["available"] is False and "energy-meter is not installed" in energy["reason"]
    assert rf.segments[0]["energy"]["available"] is False and rf.segments[0]["power_trace"] == {}
    rep = tmp_path / "rep"
    assert main(["report", str(out), "--out", str(rep)]) == 0
    md = (rep / "table2.md").read_text()
    assert "| Episode energy (kJ) | n/a |" in md and "energy-meter is not installed" in md
    assert "no power trace recorded" in (rep / "report.md").read_text()


def test_energy_rows_carry_provenance(tmp_path):
    pytest.importorskip("energy_meter")
    out = tmp_path / "r"
    assert run("--agent", "scripted", "--setting", "move", "--episodes", 1, "--out", out) == 0
    rf = read_results(out / "scripted_move.jsonl")
    e = rf.episodes[0]["energy"]
    assert e["available"] and e["total_j"]["value"] > 0 and e["total_j"]["unit"] == "J"
    assert e["total_j"]["provenance"] in ("counter", "integrated", "estimated")
    assert abs(e["duration_s"] - rf.episodes[0]["wall_time_s"]) < 0.5
    seg = rf.segments[0]
    assert seg["idle"]["format"] == "energy-meter-idle" and seg["energy"]["available"]


def test_video_of_the_first_episode(tmp_path):
    out = tmp_path / "r"
    assert run("--agent", "scripted", "--setting", "move", "--episodes", 2, "--out", out, "--no-energy",
               "--video", 1, "--camera-size", 64) == 0
    rows = read_results(out / "scripted_move.jsonl").episodes
    path = out / "videos" / "scripted_move_ep000.mp4"
    assert rows[0]["video"] == str(path) and rows[1]["video"] is None
    cap = cv2.VideoCapture(str(path))
    frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    ok, frame = cap.read()
    cap.release()
    assert ok and frame.shape == (64 + 22, 128, 3)
    assert frames == rows[0]["steps"] + 1
    assert frame[:22].mean() > 200  # the white band with the command
    # the recorded episode plays the same as an unrecorded one would
    assert rows[0]["success"]


def test_expert_and_harness_agree_on_a_full_game(tmp_path):
    """A scripted hanoi3 game through the harness takes the steps the bare expert loop takes."""
    import gymnasium as gym

    out = tmp_path / "r"
    assert run("--agent", "scripted", "--setting", "hanoi3", "--episodes", 1, "--out", out, "--no-energy") == 0
    (row,) = read_results(out / "scripted_hanoi3.jsonl").episodes
    assert row["success"] and row["subtasks_completed"] == 14 and row["termination"] == "success"
    spec = episode_specs("hanoi3", "tower", 1)[0]
    env = gym.make("HanoiRobosuite-v0", n_blocks=3, obs_mode="state", cameras=())
    obs, info = env.reset(seed=spec.seed, options=spec.reset_options())
    expert, steps = ScriptedExpert.from_reset_info(info), 0
    while True:
        obs, _, terminated, truncated, step_info = env.step(expert.act(obs))
        steps += 1
        if terminated or truncated:
            break
    env.close()
    assert steps == row["steps"] and step_info["success"]
    assert json.dumps(row["final_state"]) == json.dumps(step_info["symbolic_state"])
