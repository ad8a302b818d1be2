"""An environment left open at interpreter exit frees its GL context quietly."""

import os
import subprocess
import sys

SNIPPET = "import gymnasium as gym, hanoi_env; e = gym.make('HanoiRobosuite-v0'); e.reset(seed=0)"


def test_unclosed_env_exits_without_tracebacks():
    env = {**os.environ}
    env.setdefault("MUJOCO_GL", "egl")
    r = subprocess.run([sys.executable, "-c", SNIPPET], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    # robosuite logs its import-time warnings to stderr; anything else there is a failure.
    other = [ln for ln in r.stderr.splitlines() if ln.strip() and not ln.startswith("[robosuite ")]
    assert not other, r.stderr[-3000:]
