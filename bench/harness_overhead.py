"""Per-step overhead of the hanoi-bench episode loop against raw env stepping (target < 5 %).

The same env, the same reset and the same pre-drawn action sequence, stepped two ways:

- raw: ``obs, r, terminated, truncated, info = env.step(actions[t])`` in a plain loop;
- harness: :func:`hanoi_env.benchmark.run.runner.run_episode` with an agent that replays
  ``actions[t]`` (so no agent compute is counted), with and without an energy-meter
  window around the episode.

Two env configurations: no cameras (``cameras=()``, the fastest stepping, so the worst
case for a relative overhead) and both 256x256 cameras (the evaluation setting). The
no-progress limit is lifted so every episode runs the full step count. Rounds are
interleaved and the median per-step time is reported. Separately, the harness's own
bookkeeping per step is timed against a stub env whose ``step`` does nothing, which is
free of simulator noise.

    python bench/harness_overhead.py [--steps 1000] [--camera-steps 200] [--rounds 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np

import hanoi_env  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from hanoi_env.benchmark.agents import AgentRequirements
from hanoi_env.benchmark.run.episode import EpisodeLimits, run_episode
from hanoi_env.benchmark.run.runner import EnvConfig, quiet_robosuite
from hanoi_env.benchmark.settings import episode_specs


class Replay:
    """Returns pre-drawn actions; declares the cameras of the configuration measured."""

    privileged = False

    def __init__(self, actions: np.ndarray, cameras: tuple[str, ...]):
        self.actions = actions
        self.cameras = cameras
        self.t = 0

    def reset(self, observation, info):
        self.t = 0

    def act(self, observation):
        a = self.actions[self.t]
        self.t += 1
        return a


def raw_loop(env, spec, actions: np.ndarray) -> tuple[float, float]:
    """(wall, process CPU) seconds per step of the plain loop (reset excluded)."""
    env.reset(seed=spec.seed, options=spec.reset_options())
    t0, c0 = time.perf_counter(), time.process_time()
    for a in actions:
        _obs, _r, terminated, truncated, _info = env.step(a)
        if terminated or truncated:
            raise RuntimeError("episode ended early; lift the no-progress limit")
    return (time.perf_counter() - t0) / len(actions), (time.process_time() - c0) / len(actions)


def harness_loop(env, spec, actions: np.ndarray, cameras, energy=None) -> tuple[float, float]:
    """(wall, process CPU) seconds per step of run_episode (its env reset included, as a bound)."""
    agent = Replay(actions, cameras)
    req = AgentRequirements.of(agent)
    t0, c0 = time.perf_counter(), time.process_time()
    row = run_episode(env, agent, req, spec, limits=EpisodeLimits(max_steps=len(actions)), energy=energy)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    if row["steps"] != len(actions) or row["termination"] != "time_limit":
        raise RuntimeError(f"episode ended early: {row['termination']} after {row['steps']} steps")
    # run_episode's own clock (agent reset + steps) for wall time; the CPU figure also holds
    # the env reset and the start-state fingerprint, which only makes it an upper bound
    return row["wall_time_s"] / row["steps"], cpu / row["steps"] if wall > 0 else 0.0


class StubEnv:
    """Just enough of HanoiRobosuite-v0 for run_episode; step() costs nothing."""

    def __init__(self, spec):
        self.obs = {"state": np.zeros(8, np.float32)}
        self.info = {"success": False, "subtasks_completed": 0, "subtasks_total": 14, "advancement": 0.0,
                     "current_command": "Pick the blue block.", "violation": None,
                     "symbolic_state": dict(spec.initial), "steps_since_progress": 0, "termination": None}
        self.unwrapped = self

    def physics_fingerprint(self, block_ids=None):
        return {"sha256": "0" * 16, "block_pos": {str(b): [0.0, 0.0, 0.0] for b in block_ids or ()}}

    def reset(self, seed=None, options=None):
        return self.obs, {}

    def step(self, action):
        return self.obs, 0.0, False, False, self.info


def bookkeeping_us(steps: int) -> tuple[float, float]:
    """Harness time per step (µs) on the stub env, and the bare loop's, for comparison."""
    spec = episode_specs("hanoi3", "tower", 1)[0]
    actions = np.zeros((steps, 7), np.float32)
    env = StubEnv(spec)
    harness = min(harness_loop(env, spec, actions, ())[0] for _ in range(5))
    bare = []
    for _ in range(5):
        t0 = time.perf_counter()
        for a in actions:
            env.step(a)
        bare.append((time.perf_counter() - t0) / steps)
    return harness * 1e6, min(bare) * 1e6


def measure(cameras: tuple[str, ...], steps: int, rounds: int, energy_session) -> dict[str, float]:
    spec = episode_specs("hanoi3", "tower", 1)[0]
    cfg = EnvConfig(3, "hanoi", "rgb", cameras, 256, no_progress_limit=10**9)
    env = cfg.make()
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (steps, 7)).astype(np.float32)
    raw_loop(env, spec, actions[: min(50, steps)])  # warm-up: scene build, first frames
    times: dict[str, list[tuple[float, float]]] = {"raw": [], "harness": [], "harness+energy": []}
    for _ in range(rounds):
        times["raw"].append(raw_loop(env, spec, actions))
        times["harness"].append(harness_loop(env, spec, actions, cameras))
        if energy_session is not None:
            times["harness+energy"].append(harness_loop(env, spec, actions, cameras, energy_session))
    env.close()
    out = {}
    for k, v in times.items():
        if v:
            out[k] = statistics.median(w for w, _ in v)
            out[k + " cpu"] = statistics.median(c for _, c in v)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=1000, help="steps per episode without cameras")
    p.add_argument("--camera-steps", type=int, default=200, help="steps per episode with both cameras")
    p.add_argument("--rounds", type=int, default=3)
    args = p.parse_args()
    quiet_robosuite()
    from hanoi_env.benchmark.run.energy import open_energy

    session = open_energy(True)
    energy = session if session.available else None
    print(f"machine: {platform.node()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
          f"load average {os.getloadavg()[0]:.2f}; energy-meter: {'yes' if energy else session.reason}")
    h_us, bare_us = bookkeeping_us(args.steps)
    rows = []
    for label, cams, n in (("no cameras", (), args.steps),
                           ("agentview + wrist, 256x256", ("agentview_image", "wrist_image"), args.camera_steps)):
        r = measure(cams, n, args.rounds, energy)
        rows.append((label, n, r))
    session.close()
    print()
    print("| env | clock | steps x rounds | raw step | harness step | overhead | harness + energy window | overhead |")
    print("|---|---|---|---:|---:|---:|---:|---:|")
    for label, n, r in rows:
        for clock, suffix in (("wall", ""), ("process CPU", " cpu")):
            raw = r["raw" + suffix]
            h = r["harness" + suffix]
            cells = [f"{raw * 1e3:.3f} ms", f"{h * 1e3:.3f} ms", f"{(h / raw - 1) * 100:+.2f} %"]
            if "harness+energy" + suffix in r:
                he = r["harness+energy" + suffix]
                cells += [f"{he * 1e3:.3f} ms", f"{(he / raw - 1) * 100:+.2f} %"]
            else:
                cells += ["n/a", "n/a"]
            print(f"| {label} | {clock} | {n} x {args.rounds} | " + " | ".join(cells) + " |")
    fastest = min(r["raw"] for _, _, r in rows) * 1e6
    print()
    print(f"Harness bookkeeping on a stub env (step() free): {h_us:.2f} µs per step "
          f"(bare loop over the stub: {bare_us:.2f} µs), i.e. {(h_us - bare_us) / fastest * 100:.2f} % "
          f"of the fastest real step ({fastest / 1e3:.3f} ms).")


if __name__ == "__main__":
    main()
