"""``hanoi-env collect --workers N``: the same bytes as a serial collection, kill + resume, bad input."""

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from collect_kill import cli, kill_after_first_episode_then_resume

pytest.importorskip("lerobot")

from hanoi_env.collect.parallel import WorkerConfig, _reusable, _write_staged, staged_path
from hanoi_env.collect.presets import episode_specs
from hanoi_env.collect.runner import STAGING, CollectionError, EpisodeOutcome, collect

# three short single-block demonstrations (about 220 frames each), labels and node transitions
PRESET, EPISODES, SEED, N_BLOCKS = "nsm-50", 3, 3, 1


def tree(root: Path) -> dict[str, str]:
    """Every directory and file under ``root``: ``"dir"`` or the file's SHA-256."""
    return {str(p.relative_to(root)): "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*"))}




@pytest.fixture(scope="module")
def serial(tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """A serial collection's files; each test collects again into the same (emptied) path,
    because the Hugging Face fingerprint in each data file hashes paths under it."""
    out = tmp_path_factory.mktemp("collect") / "ds"
    summary = collect(out, PRESET, EPISODES, SEED, N_BLOCKS, workers=1, progress=False)
    assert summary.saved == EPISODES
    files = tree(out)
    shutil.rmtree(out)
    return out, files


def test_parallel_collection_is_byte_identical_to_serial(serial):
    out, expected = serial
    shutil.rmtree(out, ignore_errors=True)
    summary = collect(out, PRESET, EPISODES, SEED, N_BLOCKS, workers=2, progress=False)
    assert summary.saved == EPISODES and summary.failed == 0
    assert not any(STAGING in k for k in expected)
    assert {"node_transitions.json", "meta/stats.json", "meta/info.json", "hanoi_episodes.jsonl"} <= set(expected)
    assert tree(out) == expected


def test_killed_parallel_collection_resumes_to_the_same_bytes(serial):
    out, expected = serial
    shutil.rmtree(out, ignore_errors=True)
    args = ["--preset", PRESET, "--episodes", str(EPISODES), "--seed", str(SEED), "--n-blocks", str(N_BLOCKS),
            "--workers", "2", "--out", str(out)]
    kill_after_first_episode_then_resume(out, args, EPISODES)
    assert tree(out) == expected


KILL_INSIDE_A_SAVE = f"""
import os, signal, sys
import lerobot.datasets.lerobot_dataset as lds
from hanoi_env.collect.runner import collect
write_info = lds.write_info
def write_info_then_die(info, root):  # LeRobot writes info.json before it closes the data files
    write_info(info, root)
    if info["total_episodes"] == int(sys.argv[2]):
        os.kill(os.getpid(), signal.SIGKILL)
lds.write_info = write_info_then_die
collect(sys.argv[1], {PRESET!r}, {EPISODES}, {SEED}, {N_BLOCKS}, workers=1, progress=False)
"""


@pytest.mark.parametrize("episode", [pytest.param(1, marks=pytest.mark.slow), 2])
def test_kill_inside_a_save_is_rolled_back_on_resume(serial, episode):
    """Killed while LeRobot saves the ``episode``-th episode (info.json counts it, its data
    file is not closed): --resume rolls the save back (the first: starts afresh) and ends
    with the same bytes."""
    out, expected = serial
    shutil.rmtree(out, ignore_errors=True)
    r = subprocess.run([sys.executable, "-c", KILL_INSIDE_A_SAVE, str(out), str(episode)], capture_output=True,
                       text=True)
    assert r.returncode == -signal.SIGKILL, r.stderr[-2000:]
    assert json.loads((out / "meta" / "info.json").read_text())["total_episodes"] == episode
    assert (out / ".hanoi_checkpoint").is_dir()
    args = ["--preset", PRESET, "--episodes", str(EPISODES), "--seed", str(SEED), "--n-blocks", str(N_BLOCKS),
            "--workers", "2", "--out", str(out), "--resume"]
    r = subprocess.run(cli(*args), capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["skipped_existing"] == episode - 1 and summary["saved"] == EPISODES - episode + 1
    assert tree(out) == expected


def test_a_dead_worker_is_a_one_line_error_not_a_hang(tmp_path):
    out = tmp_path / "ds"
    args = ["--preset", PRESET, "--episodes", str(EPISODES), "--seed", str(SEED), "--n-blocks", str(N_BLOCKS),
            "--workers", "2", "--out", str(out)]
    proc = subprocess.Popen(cli(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not list((out / STAGING).glob("claim-000000.*")):
            time.sleep(0.1)
        (claim,) = (out / STAGING).glob("claim-000000.*")
        os.kill(int(claim.name.rpartition(".")[2]), signal.SIGKILL)  # the worker with episode 0
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 1, err[-4000:]
    last = err.strip().splitlines()[-1]
    assert last.startswith("hanoi-env: error: worker process ") and "simulated episode 0" in last, err[-4000:]


def test_resume_reuses_only_staged_episodes_of_this_collection(tmp_path):
    specs = episode_specs(PRESET, EPISODES, SEED, N_BLOCKS)
    config = WorkerConfig(PRESET, N_BLOCKS, None, 3, SEED, False, 1)
    staging = tmp_path / STAGING
    staging.mkdir()
    outcome = EpisodeOutcome(specs[1], False, {"termination": "no_progress"}, [])
    _write_staged(staged_path(tmp_path, 1), config.header(specs[1]), outcome, [])
    other = WorkerConfig(PRESET, N_BLOCKS, "Play Towers of Hanoi", 3, SEED, False, 1)  # another prompt
    _write_staged(staged_path(tmp_path, 2), other.header(specs[2]), outcome, [])
    (staging / "episode-000000.123.tmp.npz").write_bytes(b"half a file")
    assert _reusable(tmp_path, specs, config) == {1}
    assert sorted(p.name for p in staging.iterdir()) == [staged_path(tmp_path, 1).name]
    assert _reusable(tmp_path, specs[2:], config) == set()  # spec 1 is saved now: its file goes
    assert not any(staging.iterdir())


@pytest.mark.parametrize("value", ["0", "-2", "1.5", "two"])
def test_bad_workers_is_a_one_line_error(tmp_path, value):
    r = subprocess.run(cli("--preset", PRESET, "--workers", value, "--out", str(tmp_path / "x")),
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "argument --workers: expected an integer" in r.stderr
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("value", [0, -1, True, 2.0, "2"])
def test_bad_workers_through_the_api_is_a_collection_error(tmp_path, value):
    with pytest.raises(CollectionError, match="workers must be a positive integer"):
        collect(tmp_path / "x", PRESET, 1, workers=value, progress=False)
    assert not (tmp_path / "x").exists()
