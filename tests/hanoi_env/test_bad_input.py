"""hanoi-env and hanoi-bench on careless input: a one-line error (exit 2) or the right result, never a
traceback, a silent no-op or a hang; an environment used after its end or its close says so."""

import importlib.util
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import hanoi_env  # noqa: F401


def cli(module: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=300)


def one_line_error(r: subprocess.CompletedProcess, *needles: str) -> None:
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr
    last = r.stderr.strip().splitlines()[-1]
    for needle in needles:
        assert needle in last, last


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad")
    (root / "binary.jsonl").write_bytes(bytes(range(128, 256)) * 8)
    (root / "a-file").write_text("not a folder")
    (root / "fake-dataset" / "meta").mkdir(parents=True)
    (root / "fake-dataset" / "meta" / "info.json").write_text('{"codebase_version": "v3.0", "total_episodes": 1}')
    return root


CASES = {
    # name: (module, args, what the error line says); {root} is a scratch folder
    "bench run: a stray option names the command": (
        "hanoi_env.benchmark.cli", ["run", "--agent", "random", "--setting", "move", "--bogus"],
        ["hanoi-bench run: error", "--bogus"]),
    "bench run: a million episodes": (
        "hanoi_env.benchmark.cli", ["run", "--agent", "random", "--setting", "move", "--episodes", "1000000",
                                    "--episode-range", "0:1", "--out", "{root}/r"], ["100,000"]),
    "bench report: a binary file": (
        "hanoi_env.benchmark.cli", ["report", "{root}/binary.jsonl", "--out", "{root}/rep"], ["not UTF-8"]),
    "bench report: --out inside a file": (
        "hanoi_env.benchmark.cli", ["report", "{root}/binary.jsonl", "--out", "{root}/a-file/rep"], ["a-file"]),
    "collect: --out is a file": (
        "hanoi_env.cli", ["collect", "--preset", "nsm-50", "--out", "{root}/a-file"], ["is a file"]),
    "collect: --out under a file": (
        "hanoi_env.cli", ["collect", "--preset", "nsm-50", "--out", "{root}/a-file/x"], ["a-file is a file"]),
    "stats: a dataset LeRobot cannot read": (
        "hanoi_env.cli", ["stats", "{root}/fake-dataset"], ["LeRobot cannot read", "fake-dataset"]),
    "show: --out that is not a video": (
        "hanoi_env.cli", ["show", "{root}/fake-dataset", "--out", "{root}/x.txt"], ["give a .mp4 file"]),
}


@pytest.mark.parametrize("name", list(CASES))
def test_bad_input_is_a_one_line_error(files, name):
    module, args, needles = CASES[name]
    if name.startswith("stats") and importlib.util.find_spec("lerobot") is None:
        needles = ["needs lerobot"]  # hanoi-env installed without its datasets extra
    r = cli(module, *(a.format(root=files) for a in args))
    one_line_error(r, *needles)


def test_show_checks_where_it_writes(tmp_path):
    from hanoi_env.collect.viewer import video_path

    assert video_path(tmp_path, 3, None) == tmp_path / "episode_0003.mp4"
    assert video_path(tmp_path, 3, tmp_path) == tmp_path / "episode_0003.mp4"  # a folder: the file goes inside
    assert video_path(tmp_path, 3, tmp_path / "v.mp4") == tmp_path / "v.mp4"
    with pytest.raises(ValueError, match=r"give a \.mp4 file or an existing folder"):
        video_path(tmp_path, 3, tmp_path / "x.txt")
    with pytest.raises(ValueError, match="does not exist"):
        video_path(tmp_path, 3, tmp_path / "missing" / "v.mp4")


@pytest.fixture(scope="module")
def env():
    e = gym.make("HanoiRobosuite-v0", n_blocks=1, obs_mode="state", cameras=(), no_progress_limit=2)
    yield e
    e.close()


def test_step_after_the_end_warns_once(env):
    env.reset(seed=0)
    hold = np.zeros(7, np.float32)
    truncated = False
    for _ in range(10):
        *_, terminated, truncated, _ = env.step(hold)
        if terminated or truncated:
            break
    assert truncated  # no progress for 2 steps
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env.step(hold)
        env.step(hold)
    after_end = [w for w in caught if "after the episode ended" in str(w.message)]
    assert len(after_end) == 1
    env.reset(seed=1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env.step(hold)
    assert not [w for w in caught if "after the episode ended" in str(w.message)]


def test_a_closed_env_refuses_further_use():
    e = gym.make("HanoiRobosuite-v0", n_blocks=1, obs_mode="state", cameras=())
    e.reset(seed=0)
    e.close()
    with pytest.raises(RuntimeError, match="closed"):
        e.unwrapped.step(np.zeros(7, np.float32))
    with pytest.raises(RuntimeError, match="closed"):
        e.unwrapped.reset(seed=0)


def test_the_env_is_made_without_importing_hanoi_env_first():
    code = ("import gymnasium as gym; e = gym.make('hanoi_env:HanoiRobosuite-v0', n_blocks=1, obs_mode='state', "
            "cameras=()); e.reset(seed=0); print(type(e.unwrapped).__name__); e.close()")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and r.stdout.strip().endswith("HanoiRobosuiteEnv"), r.stderr[-2000:]
