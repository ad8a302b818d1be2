"""One writer per results file, and an --overwrite that keeps the old results until it has better."""

import os
import signal
import subprocess
import sys
import time

import pytest

from hanoi_env.benchmark.protocols import get_protocol
from hanoi_env.benchmark.results import ResultsWriter, make_header, read_results
from hanoi_env.benchmark.run.locking import ResultsLock, ResultsLockedError, lock_holder, lock_path
from hanoi_env.benchmark.settings import episode_specs


def header():
    return make_header(
        agent={"name": "random", "target": "x:random", "options": {}, "distribution": "x 1", "label": "random",
               "privileged": False, "cameras": [], "planner_guided": False},
        setting={"name": "hanoi3", "start": "tower"}, key="hanoi3", env={"obs_mode": "rgb"},
        limits={"max_steps": None, "max_seconds": None}, base_seed=0, specs=episode_specs("hanoi3", "tower", 3, 0),
        protocol=get_protocol("paper").to_dict(),
    )


def row(i):
    return {"type": "episode", "episode": i, "seed": i, "success": False, "subtasks_completed": 0,
            "subtasks_total": 14, "advancement": 0.0, "termination": "no_progress", "steps": 750, "wall_time_s": 1.0}


def test_a_second_writer_is_refused_at_once_naming_the_holder(tmp_path):
    p = tmp_path / "r.jsonl"
    with ResultsWriter(p, header()) as w:
        w.write(row(0))
        assert lock_holder(p) == str(os.getpid())
        with pytest.raises(ResultsLockedError, match=f"being written by process {os.getpid()}"):
            ResultsWriter(p, header(), resume=True)
        with pytest.raises(ResultsLockedError):
            ResultsWriter(p, header(), overwrite=True)
    assert not lock_path(p).exists() and lock_holder(p) is None
    assert read_results(p).done == {0}  # the refused writers changed nothing
    with ResultsWriter(p, header(), resume=True) as w:
        assert w.done == {0}


def test_a_killed_writer_leaves_no_lock(tmp_path):
    p = tmp_path / "r.jsonl"
    code = ("import sys, time; from hanoi_env.benchmark.run.locking import ResultsLock; "
            f"ResultsLock({str(p)!r}).acquire(); print('held', flush=True); time.sleep(60)")
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "held"
        assert lock_holder(p) == str(child.pid)
        with pytest.raises(ResultsLockedError, match=str(child.pid)):
            ResultsLock(p).acquire()
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    assert lock_path(p).exists() and lock_holder(p) is None  # a stale file, no lock: the kernel let go
    with ResultsLock(p) as lock:
        assert lock.held


def test_overwrite_keeps_the_old_file_until_the_first_new_episode(tmp_path):
    p = tmp_path / "r.jsonl"
    with ResultsWriter(p, header()) as w:
        for i in range(3):
            w.write(row(i))
    old = p.read_bytes()
    w = ResultsWriter(p, header(), overwrite=True)
    assert w.pending and p.read_bytes() == old  # nothing deleted yet
    w.write(row(0))
    assert not w.pending and read_results(p).done == {0}
    w.write(row(1))
    w.close()
    assert read_results(p).done == {0, 1}
    assert not p.with_name(p.name + ".overwrite").exists()


def test_an_overwrite_that_ends_without_an_episode_leaves_the_old_file(tmp_path):
    p = tmp_path / "r.jsonl"
    with ResultsWriter(p, header()) as w:
        w.write(row(0))
    old = p.read_bytes()
    ResultsWriter(p, header(), overwrite=True).abandon()  # e.g. the agent failed to build in its worker
    assert p.read_bytes() == old and not p.with_name(p.name + ".overwrite").exists()
    ResultsWriter(tmp_path / "new.jsonl", header()).abandon()  # a new file with no episode: none left
    assert not (tmp_path / "new.jsonl").exists()


def bench(*args: str) -> list[str]:
    return [sys.executable, "-m", "hanoi_env.benchmark.cli", "run", "--agent", "random", "--setting", "move",
            "--episodes", "3", "--max-steps", "150", "--no-energy", "--no-bars", *args]


def test_two_resumed_runs_on_one_out_one_refused_the_file_intact(tmp_path):
    out = tmp_path / "r"
    path = out / "random_move.jsonl"
    first = subprocess.Popen(bench("--out", str(out), "--resume"), stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while lock_holder(path) is None and first.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        assert lock_holder(path) is not None, "the first run never took the lock"
        t0 = time.monotonic()
        second = subprocess.run(bench("--out", str(out), "--resume"), capture_output=True, text=True, timeout=120)
        assert second.returncode == 2 and "being written by process" in second.stderr
        assert "Traceback" not in second.stderr and time.monotonic() - t0 < 60
    finally:
        assert first.wait(timeout=300) == 0, first.stderr.read()
    results = read_results(path)
    assert results.done == {0, 1, 2} and len(results.episodes) == 3 and results.complete
    again = subprocess.run(bench("--out", str(out), "--resume"), capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert len(read_results(path).episodes) == 3
