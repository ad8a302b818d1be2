"""hanoi-bench --workers and --ray: same episodes, same initial states, same format as serial."""

import os

import pytest

from hanoi_env.benchmark.cli import main
from hanoi_env.benchmark.results import read_results

ARGS = ["--agent", "scripted", "--setting", "move", "--start", "random", "--episodes", "4", "--seed", "3",
        "--no-progress", "--idle-seconds", "0.2"]
FILE = "scripted_move-random.jsonl"


def outcome(rows):
    return [(r["episode"], r["seed"], r["initial"], r["goal"], r["start"], r["steps"], r["success"]) for r in rows]


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    assert main(["run", *ARGS, "--out", str(out)]) == 0
    rf = read_results(out / FILE)
    assert rf.segments[0]["mode"] == "serial"
    return rf


def test_process_workers_match_serial(serial, tmp_path):
    assert main(["run", *ARGS, "--out", str(tmp_path), "--workers", "2"]) == 0
    rf = read_results(tmp_path / FILE)
    assert outcome(rf.episodes) == outcome(serial.episodes)
    assert {k: v for k, v in rf.header.items() if k != "created_at"} == \
        {k: v for k, v in serial.header.items() if k != "created_at"}
    pids = {r["worker"].rsplit(":", 1)[1] for r in rf.episodes}
    assert len(pids) == 2 and str(os.getpid()) not in pids
    (seg,) = rf.segments
    assert seg["mode"] == "processes" and seg["workers"] == 2 and sorted(seg["episodes"]) == [0, 1, 2, 3]
    for r in rf.episodes:  # concurrent episodes: energy only for the whole segment
        assert not r["energy"]["available"] and "concurrently in 2 worker processes" in r["energy"]["reason"]
    if serial.episodes[0]["energy"]["available"]:
        assert seg["energy"]["available"]


def test_local_ray_matches_serial(serial, tmp_path):
    ray = pytest.importorskip("ray")
    assert not ray.is_initialized()
    assert main(["run", *ARGS, "--out", str(tmp_path), "--ray", "local", "--workers", "2"]) == 0
    assert not ray.is_initialized()  # the instance started for the run is shut down
    rf = read_results(tmp_path / FILE)
    assert outcome(rf.episodes) == outcome(serial.episodes)
    pids = {r["worker"].rsplit(":", 1)[1] for r in rf.episodes}
    assert len(pids) == 2 and str(os.getpid()) not in pids  # two Ray actors did the work
    (seg,) = rf.segments
    assert seg["mode"] == "ray" and seg["workers"] == 2
    assert all("Ray" in r["energy"]["reason"] for r in rf.episodes)
