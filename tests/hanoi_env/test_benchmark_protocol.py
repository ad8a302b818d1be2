"""hanoi-bench --protocol: the paper's runner (default) versus strict, recorded and never mixed.

Kept fast: agents without cameras, explicit short episodes, the episode cap tested with a
small cap on a copy of the paper protocol (its real value, 7050, is checked as data).
"""

import dataclasses
import json
import os
import subprocess
import sys
from itertools import combinations
from typing import ClassVar

import gymnasium as gym
import numpy as np
import pytest
from oracle import move_block

from hanoi_env.benchmark.agents import resolve_agent
from hanoi_env.benchmark.cli import build_parser, main
from hanoi_env.benchmark.errors import (
    ProtocolMismatchError,
    ResultsVersionError,
    UnknownProtocolError,
)
from hanoi_env.benchmark.protocols import DEFAULT_PROTOCOL, PROTOCOLS, get_protocol
from hanoi_env.benchmark.report import load_groups, write_report
from hanoi_env.benchmark.results import VERSION, ResultsWriter, make_header, read_results
from hanoi_env.benchmark.run.episode import EpisodeLimits
from hanoi_env.benchmark.run.runner import EnvConfig, EpisodeRunner, WorkerConfig
from hanoi_env.benchmark.settings import EpisodeSpec, episode_specs, get_setting
from hanoi_env.benchmark.workflows import demo, reproduce
from hanoi_env.task import BLOCKS, Configuration, solve_tower

HALF = {b: s.half_size for b, s in BLOCKS.items()}
QUICK = ["--no-progress", "--no-energy", "--idle-seconds", "0"]
# block 2 (middle) onto block 1 (top of the left stack): an illegal move, early in the episode
ILLEGAL_SPEC = EpisodeSpec(0, 0, {"left": [3, 1], "middle": [2], "right": []},
                           {"left": [], "middle": [], "right": [3, 2, 1]})


# -- agents used by these tests (loaded as test_benchmark_protocol:Name) ----------------------


class Replay:
    """Plays ``actions`` then holds still with the gripper open; reads no camera."""

    cameras = ()
    actions: ClassVar[list] = []

    def reset(self, observation, info):
        self.t = 0

    def act(self, observation):
        self.t += 1
        if self.t <= len(Replay.actions):
            return Replay.actions[self.t - 1]
        return np.array([0, 0, 0, 0, 0, 0, -1], np.float32)


class BlocksProbe:
    """Records the block ids the env's reset info gives; holds still."""

    cameras = ()
    seen: ClassVar[list] = []

    def reset(self, observation, info):
        BlocksProbe.seen.append(tuple(b["id"] for b in info["blocks"]))

    def act(self, observation):
        return np.zeros(7, np.float32)


def runner(agent, setting="hanoi3", protocol=DEFAULT_PROTOCOL, no_progress_limit=None, limits=None):
    ref = resolve_agent(f"{__name__}:{agent}")
    env = EnvConfig.for_agent(get_setting(setting), ref.requirements(), no_progress_limit=no_progress_limit,
                              protocol=protocol)
    return EpisodeRunner(WorkerConfig(ref, env, limits or EpisodeLimits()))


def run_one(agent, spec, **kw):
    r = runner(agent, **kw)
    try:
        return r.run(spec)
    finally:
        r.close()


def header(protocol="paper", version=None):
    specs = episode_specs("move", "tower", 2, 0, protocol)
    h = make_header(agent={"name": "random", "target": "x:random", "options": {}, "distribution": None,
                           "label": "random", "privileged": False, "cameras": [], "planner_guided": False},
                    setting={"name": "move", "start": "tower", "title": "Individual Move"}, key="move",
                    env={"obs_mode": "rgb", "no_progress_limit": 750},
                    limits={"max_steps": None, "max_seconds": None}, base_seed=0, specs=specs,
                    protocol=get_protocol(protocol).to_dict())
    return h if version is None else h | {"version": version}


# -- the protocols as data ----------------------------------------------------------------------


def test_paper_protocol_is_the_default_and_has_the_papers_numbers():
    assert DEFAULT_PROTOCOL == "paper" and get_protocol() is PROTOCOLS["paper"]
    paper, strict = PROTOCOLS["paper"], PROTOCOLS["strict"]
    assert (paper.illegal_move, paper.max_episode_steps, paper.no_progress_limit) == ("allow", 7050, 750)
    assert paper.block_pool == (1, 2, 3, 4)
    assert (strict.illegal_move, strict.max_episode_steps, strict.no_progress_limit, strict.block_pool) == \
        ("fail", None, 750, None)
    with pytest.raises(UnknownProtocolError, match=r"'libero'.*paper, strict"):
        get_protocol("libero")
    for command in (["run", "--agent", "x", "--setting", "move"], ["demo"], ["reproduce"]):
        assert build_parser().parse_args(command).protocol == "paper", command
        assert build_parser().parse_args([*command, "--protocol", "strict"]).protocol == "strict"
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["run", "--agent", "x", "--setting", "move", "--protocol", "lenient"])
    assert exc.value.code == 2


def test_env_config_follows_the_protocol():
    req = resolve_agent("random").requirements()
    paper = EnvConfig.for_agent(get_setting("hanoi3"), req)
    assert (paper.illegal_move, paper.max_episode_steps, paper.no_progress_limit) == ("allow", 7050, 750)
    strict = EnvConfig.for_agent(get_setting("hanoi3"), req, protocol="strict")
    assert (strict.illegal_move, strict.max_episode_steps, strict.no_progress_limit) == ("fail", None, 750)
    # the protocol's cap and a user's --max-steps: the smaller wins
    assert EpisodeLimits().capped(7050).max_steps == 7050
    assert EpisodeLimits(100, 2.0).capped(7050) == EpisodeLimits(100, 2.0)
    assert EpisodeLimits(9000).capped(7050).max_steps == 7050 and EpisodeLimits().capped(None) == EpisodeLimits()


# -- the episode list: 3 of the 4 paper blocks per episode seed ---------------------------------


def test_three_block_settings_draw_three_of_the_four_paper_blocks_per_seed():
    subsets = set(combinations((1, 2, 3, 4), 3))
    for setting in ("move", "hanoi3"):
        for start in ("tower", "random"):
            specs = episode_specs(setting, start, 40, 5)
            assert specs == episode_specs(setting, start, 40, 5)  # deterministic
            assert all(s.blocks in subsets for s in specs)
            assert {s.blocks for s in specs} == subsets  # varies with the seed, every subset used
            assert [s.blocks for s in specs] == [PROTOCOLS["paper"].block_ids(3, s.seed) for s in specs]
    # drawn from the seed alone: the same blocks for the same seed in every 3-block setting
    assert ([s.blocks for s in episode_specs("move", "tower", 20)]
            == [s.blocks for s in episode_specs("hanoi3", "random", 20)])
    assert {s.blocks for s in episode_specs("hanoi4", "tower", 10)} == {(1, 2, 3, 4)}
    assert {s.blocks for s in episode_specs("hanoi5", "random", 10)} == {(1, 2, 3, 4, 5)}
    for setting, ids in (("move", (1, 2, 3)), ("hanoi3", (1, 2, 3)), ("hanoi4", (1, 2, 3, 4))):
        assert {s.blocks for s in episode_specs(setting, "random", 20, protocol="strict")} == {ids}


def test_move_setting_enumerates_the_tower_game_over_the_drawn_blocks():
    for spec in episode_specs("move", "tower", 14):
        plan = solve_tower(list(spec.blocks))
        config = Configuration.tower(spec.blocks, "left")
        for m in plan[: spec.index % 7]:
            config = config.apply(m)
        assert Configuration.from_mapping(spec.initial) == config
        assert Configuration.from_mapping(spec.goal) == config.apply(plan[spec.index % 7])


def test_the_draw_is_identical_in_another_process():
    code = ("import json; from hanoi_env.benchmark.settings import episode_specs; "
            "print(json.dumps([s.to_dict() for s in episode_specs('hanoi3', 'random', 12, 3)]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "PYTHONHASHSEED": "12345"}, check=True)
    assert json.loads(out.stdout) == json.loads(
        json.dumps([s.to_dict() for s in episode_specs("hanoi3", "random", 12, 3)]))


def test_harness_resets_the_env_with_the_drawn_blocks(tmp_path):
    BlocksProbe.seen = []
    out = tmp_path / "r"
    assert main(["run", "--agent", f"{__name__}:BlocksProbe", "--setting", "hanoi3", "--episodes", "3",
                 "--out", str(out), "--max-steps", "2", *QUICK]) == 0
    specs = episode_specs("hanoi3", "tower", 3)
    assert BlocksProbe.seen == [s.blocks for s in specs]
    rows = read_results(out / f"{__name__}-BlocksProbe_hanoi3.jsonl").episodes
    assert [r["initial"] for r in rows] == [s.initial for s in specs]
    assert [sorted(map(int, r["start"]["block_pos"])) for r in rows] == [list(s.blocks) for s in specs]


# -- how episodes end ---------------------------------------------------------------------------


class _Recorder(gym.Wrapper):
    """Records the actions played and the step at which the detector first saw a violation."""

    def __init__(self, env):
        super().__init__(env)
        self.actions, self.violated_at = [], None

    def step(self, action):
        self.actions.append(np.array(action, np.float32))
        result = self.env.step(action)
        if self.violated_at is None and result[4]["violation"] is not None:
            self.violated_at = len(self.actions)
        return result


@pytest.fixture(scope="module")
def illegal_actions():
    """The oracle's actions for ILLEGAL_SPEC (block 2 onto block 1), up to the step of the violation."""
    env = _Recorder(gym.make("HanoiRobosuite-v0", n_blocks=3, obs_mode="state", cameras=(), illegal_move="allow"))
    obs, _ = env.reset(seed=ILLEGAL_SPEC.seed, options=ILLEGAL_SPEC.reset_options())
    move_block(env, obs, 2, 1, HALF)
    env.close()
    assert env.violated_at is not None, "the oracle did not make the illegal move"
    return env.actions[: env.violated_at], env.violated_at


def test_strict_protocol_ends_the_episode_on_an_illegal_move(illegal_actions):
    Replay.actions, k = illegal_actions
    row = run_one("Replay", ILLEGAL_SPEC, protocol="strict", no_progress_limit=k + 30)
    assert row["termination"] == "illegal_move" and row["steps"] == k and not row["success"]
    assert "placed on the smaller block 1" in row["violation"]


def test_paper_protocol_goes_on_after_an_illegal_move(illegal_actions):
    Replay.actions, k = illegal_actions
    row = run_one("Replay", ILLEGAL_SPEC, no_progress_limit=k + 30)  # the default protocol: paper
    assert row["termination"] == "no_progress" and row["steps"] > k and not row["success"]
    assert "placed on the smaller block 1" in row["violation"]  # recorded, not fatal


def test_paper_protocol_caps_the_episode_at_its_horizon():
    (spec,) = episode_specs("hanoi3", "tower", 1)
    capped = dataclasses.replace(PROTOCOLS["paper"], max_episode_steps=25)
    row = run_one("BlocksProbe", spec, protocol=capped, no_progress_limit=10_000)
    assert row["termination"] == "time_limit" and row["steps"] == 25
    row = run_one("BlocksProbe", spec, protocol=capped, no_progress_limit=10_000, limits=EpisodeLimits(10))
    assert row["termination"] == "time_limit" and row["steps"] == 10  # a smaller --max-steps wins
    row = run_one("BlocksProbe", spec, protocol="strict", no_progress_limit=40)
    assert row["termination"] == "no_progress" and row["steps"] == 40  # strict: no cap


# -- results files and reports ------------------------------------------------------------------


def test_default_protocol_is_recorded_in_the_header_and_named_in_the_report(tmp_path):
    out = tmp_path / "r"
    assert main(["run", "--agent", "random", "--setting", "move", "--episodes", "1", "--out", str(out),
                 "--no-progress-limit", "20", *QUICK]) == 0
    h = read_results(out / "random_move.jsonl").header
    assert h["version"] == VERSION == 2
    assert h["protocol"] == {"name": "paper", "illegal_move": "allow", "max_episode_steps": 7050,
                             "no_progress_limit": 750, "block_pool": [1, 2, 3, 4], "cap_reference_moves": 15}
    assert h["env"]["illegal_move"] == "allow" and h["env"]["max_episode_steps"] == 7050
    rep = write_report([out], tmp_path / "rep", plots=False)
    md = (tmp_path / "rep" / "table2.md").read_text()
    assert "**Table II: power, energy and task performance (paper protocol)**" in md
    assert "Evaluation paper protocol: illegal moves do not end an episode" in md
    assert "episodes cut at" not in md  # the protocol's own cap is not a deviation
    assert "Deviates from the paper protocol (no-progress limit 20 steps (the protocol's is 750)): " in md
    assert r"\caption{Table II: power, energy and task performance (paper protocol)}" in \
        (tmp_path / "rep" / "table2.tex").read_text()
    assert rep.table2_markdown == md


def test_strict_run_is_recorded_as_strict(tmp_path):
    out = tmp_path / "r"
    assert main(["run", "--agent", "random", "--setting", "hanoi3", "--episodes", "1", "--out", str(out),
                 "--no-progress-limit", "5", "--protocol", "strict", *QUICK]) == 0
    rf = read_results(out / "random_hanoi3.jsonl")
    assert rf.header["protocol"]["name"] == "strict" and rf.header["env"]["illegal_move"] == "fail"
    assert rf.header["env"]["max_episode_steps"] is None
    assert rf.episodes[0]["initial"] == {"left": [3, 2, 1], "middle": [], "right": []}


def test_resume_under_another_protocol_is_refused(tmp_path, capsys):
    p = tmp_path / "r.jsonl"
    ResultsWriter(p, header("paper")).close()
    with pytest.raises(ProtocolMismatchError, match=r"'paper' evaluation protocol, this run uses 'strict'"):
        ResultsWriter(p, header("strict"), resume=True)
    out = tmp_path / "out"
    base = ["run", "--agent", "random", "--setting", "move", "--episodes", "1", "--out", str(out),
            "--no-progress-limit", "5", *QUICK]
    assert main([*base, "--protocol", "strict"]) == 0
    before = (out / "random_move.jsonl").read_text()
    capsys.readouterr()
    assert main([*base, "--resume"]) == 2  # the default, paper, on a strict file
    err = capsys.readouterr().err
    assert "'strict' evaluation protocol" in err and "'paper'" in err and "--protocol strict" in err
    assert (out / "random_move.jsonl").read_text() == before  # untouched
    assert main([*base, "--resume", "--protocol", "strict"]) == 0  # the same protocol resumes


def test_a_report_never_mixes_protocols(tmp_path, capsys):
    a, b = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    ResultsWriter(a, header("paper")).close()
    ResultsWriter(b, {**header("strict"), "agent": {**header()["agent"], "name": "other", "label": "other"}}).close()
    with pytest.raises(ProtocolMismatchError, match=r"'paper': .*a\.jsonl; 'strict': .*b\.jsonl"):
        load_groups([a, b])
    assert main(["report", str(a), str(b), "--out", str(tmp_path / "rep")]) == 2
    assert "different evaluation protocols" in capsys.readouterr().err


def test_old_version_results_are_refused_with_what_to_do(tmp_path, capsys):
    p = tmp_path / "random_move.jsonl"
    old = {k: v for k, v in header(version=1).items() if k != "protocol"} | {"hanoi_env_version": "0.1.0"}
    p.write_text(json.dumps(old) + "\n")
    with pytest.raises(ResultsVersionError, match=r"version 1 .*reads version 2 only.*evaluation protocol.*Re-run"):
        read_results(p)
    assert main(["report", str(p), "--out", str(tmp_path / "rep")]) == 2
    assert "Re-run the episodes" in capsys.readouterr().err
    assert main(["run", "--agent", "random", "--setting", "move", "--episodes", "2", "--out", str(tmp_path),
                 "--resume", "--no-progress-limit", "5", *QUICK]) == 2
    err = capsys.readouterr().err
    assert "cannot resume" in err and "version 1" in err and "delete the file" in err
    assert p.read_text() == json.dumps(old) + "\n"  # never rewritten or mixed


# -- demo and reproduce -------------------------------------------------------------------------


def test_demo_and_reproduce_take_and_name_the_protocol(tmp_path, capsys):
    demo(tmp_path / "demo", agent="random", setting="move", episodes=1, video=0, energy=False, progress=False,
         protocol="strict")
    assert "strict protocol" in capsys.readouterr().out
    assert read_results(tmp_path / "demo" / "results" / "random_move.jsonl").header["protocol"]["name"] == "strict"
    assert "(strict protocol)" in (tmp_path / "demo" / "report" / "report.md").read_text()
    md = tmp_path / "RESULTS.md"
    reproduce(md, results_dir=tmp_path / "res", agents=["random"], settings=["move"], episodes=1, idle_seconds=0,
              energy=False, progress=False, protocol="strict")
    text = md.read_text()
    assert "Evaluation strict protocol: an illegal move ends the episode" in text and "`--protocol strict`" in text
    assert "(strict protocol)" in text
    assert read_results(tmp_path / "res" / "random_move.jsonl").header["protocol"]["name"] == "strict"
