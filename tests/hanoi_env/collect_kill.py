"""Shared by the collection tests: kill a ``--workers 2`` collection mid-run, then resume it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "hanoi_env.cli", "collect", *args]


def kill_after_first_episode_then_resume(out: Path, args: list[str], episodes: int) -> None:
    """Run ``hanoi-env collect ARGS`` (its ``--out`` is ``out``), SIGKILL the writer and its
    workers once the first episode is recorded, resume, and check nothing was lost or done twice."""
    proc = subprocess.Popen(cli(*args), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    records = out / "hanoi_episodes.jsonl"
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if records.exists() and records.read_text().count("\n") >= 1:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the collection ended before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)  # the writer and both workers, mid-run
    proc.wait()
    saved = records.read_text().count("\n")
    assert 1 <= saved < episodes
    r = subprocess.run(cli(*args, "--resume"), capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    # the record is written inside its episode's save checkpoint: a kill after the record but
    # before the checkpoint is dropped rolls that episode back, and the resume collects it again
    assert summary["skipped_existing"] in (saved, saved - 1), (summary, saved)
    assert summary["skipped_existing"] + summary["saved"] == episodes, summary
