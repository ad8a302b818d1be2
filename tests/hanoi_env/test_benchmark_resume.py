"""hanoi-bench resume: a killed or interrupted run continues to exactly N episodes."""

import os
import signal
import subprocess
import sys
import time

from hanoi_env.benchmark.results import read_results


def command(out, episodes):
    return [sys.executable, "-m", "hanoi_env.benchmark.cli", "run", "--agent", "random", "--setting", "move",
            "--episodes", str(episodes), "--out", str(out), "--no-energy", "--no-progress",
            "--no-progress-limit", "250"]


def episode_lines(path):
    if not path.exists():
        return 0
    return sum(1 for line in path.read_text().splitlines() if '"type":"episode"' in line)


def start_and_wait(cmd, path, rows, timeout=180):
    # A shell's background jobs inherit SIGINT ignored (and Python then never installs its
    # KeyboardInterrupt handler): restore the default so the Ctrl-C test means something.
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    t0 = time.monotonic()
    while episode_lines(path) < rows:
        if proc.poll() is not None:
            raise AssertionError(f"the run ended early (rc {proc.returncode}): {proc.stderr.read()}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            raise AssertionError("no results in time")
        time.sleep(0.05)
    return proc


def test_killed_run_resumes_to_exactly_n_episodes(tmp_path):
    out, n = tmp_path / "r", 6
    path = out / "random_move.jsonl"
    proc = start_and_wait(command(out, n), path, 2)
    proc.kill()  # SIGKILL: no chance to clean up
    proc.wait(30)
    before = read_results(path)
    assert 2 <= len(before.episodes) < n and before.segments == []
    kept = {r["episode"]: r for r in before.episodes}
    with open(path, "a") as f:  # as if killed in the middle of writing a row
        f.write('{"type":"episode","episode":5,"seed":5,"succ')
    done = subprocess.run([*command(out, n), "--resume"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    after = read_results(path)  # raises on a duplicate episode
    assert [r["episode"] for r in after.episodes] == list(range(n))
    assert not after.dropped_partial_line
    for i, r in kept.items():
        assert after.episodes[i] == r  # finished episodes are kept as they were
    (segment,) = after.segments
    assert sorted(segment["episodes"]) == sorted(set(range(n)) - set(kept)) and segment["status"] == "completed"
    again = subprocess.run([*command(out, n), "--resume"], capture_output=True, text=True, timeout=120)
    assert again.returncode == 0 and len(read_results(path).episodes) == n  # nothing left to run


def test_ctrl_c_keeps_finished_episodes(tmp_path):
    out, n = tmp_path / "r", 12  # enough that the run cannot finish before the signal lands
    path = out / "random_move.jsonl"
    proc = start_and_wait(command(out, n), path, 1)
    os.kill(proc.pid, signal.SIGINT)
    assert proc.wait(60) == 130
    assert "--resume" in proc.stderr.read()
    rf = read_results(path)
    assert 1 <= len(rf.episodes) < n
    assert rf.segments[-1]["status"] == "interrupted"
    assert sorted(rf.segments[-1]["episodes"]) == [r["episode"] for r in rf.episodes]
    done = subprocess.run([*command(out, n), "--resume"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert [r["episode"] for r in read_results(path).episodes] == list(range(n))
