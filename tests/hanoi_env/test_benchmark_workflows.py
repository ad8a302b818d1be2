"""hanoi-bench demo and reproduce, end to end (the Makefile's demo and reproduce targets)."""

import subprocess
import sys
import time

import cv2
import pytest

from hanoi_env.benchmark.cli import main
from hanoi_env.benchmark.results import read_results
from hanoi_env.benchmark.workflows import best_agent


def test_best_agent_falls_back_to_the_scripted_reference():
    name, skipped = best_agent(("no-such-agent", "scripted"))
    assert name == "scripted" and skipped == ["no-such-agent: not installed"]


def test_reproduce_writes_results_md(tmp_path, capsys):
    md = tmp_path / "docs" / "RESULTS.md"
    args = ["reproduce", "--out", str(md), "--results", str(tmp_path / "res"), "--agents", "scripted,random",
            "--setting", "move", "--episodes", "1", "--idle-seconds", "0.2", "--no-progress"]
    assert main(args) == 0
    text = md.read_text()
    assert text.startswith("# hanoi-bench results") and "hanoi-bench reproduce --out" in text
    assert "| Individual Move | Episodes | 1 | 1 |" in text and "scripted (privileged)" in text
    assert "E2E-VLA (paper)" in text and "![advancement_hist](RESULTS_files/advancement_hist.png)" in text
    assert (tmp_path / "docs" / "RESULTS_files" / "table2.tex").exists()
    first = read_results(tmp_path / "res" / "scripted_move.jsonl").episodes
    assert main(args) == 0  # a second call resumes: nothing re-run
    assert read_results(tmp_path / "res" / "scripted_move.jsonl").episodes == first


@pytest.mark.slow
def test_demo_under_ten_minutes(tmp_path):
    t0 = time.monotonic()
    out = subprocess.run([sys.executable, "-m", "hanoi_env.benchmark.cli", "demo", "--out", str(tmp_path / "demo"),
                          "--no-progress"], capture_output=True, text=True, timeout=600)
    elapsed = time.monotonic() - t0
    assert out.returncode == 0, out.stderr[-3000:]
    assert elapsed < 600
    # the best installed agent that can run: the NSM agent with its shipped model, else the scripted reference
    (results,) = (tmp_path / "demo" / "results").glob("*_hanoi3.jsonl")
    agent = results.name.split("_", 1)[0]
    assert agent in ("nsm", "scripted"), results
    assert "| 3-Block Hanoi | Episodes | 3 |" in out.stdout
    assert ("scripted (privileged)" if agent == "scripted" else "| nsm |") in out.stdout, out.stdout[-2000:]
    rf = read_results(results)
    assert len(rf.episodes) == 3 and all(r["success"] for r in rf.episodes)
    (video,) = (tmp_path / "demo" / "results" / "videos").glob("*.mp4")
    cap = cv2.VideoCapture(str(video))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == rf.episodes[0]["steps"] + 1
    ok, frame = cap.read()
    cap.release()
    assert ok and frame.shape == (256 + 22, 512, 3)
    for name in ("report.md", "table2.md", "table2.tex", "table2.csv", "advancement_hist.png"):
        assert (tmp_path / "demo" / "report" / name).exists()


@pytest.mark.slow
def test_scripted_reference_solves_every_setting(tmp_path):
    """Every unperturbed setting with the privileged expert (2 episodes each, no time limit)."""
    out = tmp_path / "r"
    assert main(["run", "--agent", "scripted", "--setting", "standard,large", "--episodes", "2", "--out", str(out),
                 "--no-progress", "--no-energy"]) == 0
    for setting, total in (("move", 2), ("hanoi3", 14), ("hanoi4", 30), ("hanoi5", 62), ("hanoi6", 126),
                           ("hanoi7", 254)):
        rows = read_results(out / f"scripted_{setting}.jsonl").episodes
        assert [r["termination"] for r in rows] == ["success", "success"], (setting, rows)
        assert all(r["subtasks_completed"] == total for r in rows)


@pytest.mark.slow
def test_random_starts_with_workers(tmp_path):
    """Random valid starts on 4 blocks, 2 processes, against the serial run."""
    base = ["run", "--agent", "scripted", "--setting", "hanoi4", "--start", "random", "--episodes", "4",
            "--no-progress", "--no-energy"]
    assert main([*base, "--out", str(tmp_path / "s")]) == 0
    assert main([*base, "--out", str(tmp_path / "w"), "--workers", "2"]) == 0
    a = read_results(tmp_path / "s" / "scripted_hanoi4-random.jsonl").episodes
    b = read_results(tmp_path / "w" / "scripted_hanoi4-random.jsonl").episodes
    key = [(r["initial"], r["start"], r["steps"], r["success"], r["subtasks_completed"]) for r in a]
    assert key == [(r["initial"], r["start"], r["steps"], r["success"], r["subtasks_completed"]) for r in b]
    assert sum(r["success"] for r in a) >= 3
