"""The hanoi-env README's Gymnasium, Stable-Baselines3 and LeRobot recipes run as shown."""

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[2] / "packages" / "hanoi-env" / "README.md"


def recipe(name: str) -> str:
    (block,) = re.findall(rf"```\w+\n# recipe: {name}\n(.*?)```", README.read_text(), re.S)
    return block


def run_python(code: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl"}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, env=env)


def test_gymnasium_recipe():
    r = run_python(recipe("gymnasium"))
    assert r.returncode == 0, r.stderr[-3000:]
    assert "Play Towers of Hanoi: the red block in the middle area, the blue block on the red block." in r.stdout
    assert "[2 2 0 0 0] (2, 64, 64, 3)" in r.stdout


def test_sb3_recipe():
    pytest.importorskip("stable_baselines3")
    r = run_python(recipe("sb3"))
    assert r.returncode == 0, r.stderr[-3000:]


def test_lerobot_recipe(tmp_path):
    pytest.importorskip("lerobot")
    from test_lerobot_plugin import tiny_act

    tiny_act(tmp_path / "policy", size=256)  # the README's policy path, an untrained ACT here
    args = shlex.split(recipe("lerobot").replace("\\\n", " "))
    assert args[0] == "lerobot-eval"
    args = [a for a in args[1:] if not a.startswith(("--policy.path=", "--output_dir="))]
    out = tmp_path / "eval"
    # the shown command, with this test's policy and output folder, and episodes cut to 30 steps
    r = subprocess.run([sys.executable, "-m", "lerobot.scripts.lerobot_eval", *args,
                        f"--policy.path={tmp_path / 'policy'}", f"--output_dir={out}", "--env.episode_length=30"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert (out / "eval_info.json").exists() and list((out / "videos").rglob("*.mp4"))
