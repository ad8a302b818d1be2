"""Steps per second of HanoiRobosuite-v0 against robosuite's stock Stack, in one run.

Four configurations, same machine, same control frequency (20 Hz), same two cameras
(agentview + robot0_eye_in_hand at 256x256) where cameras are on:

- stock ``Stack`` (Panda, OSC_POSE) with camera observations, and without;
- ``HanoiRobosuite-v0`` in rgb mode, and in state mode without cameras (``cameras=()``).

Each runs random actions after a warm-up (numba JIT, first frames). Prints a Markdown
table and, with ``--write``, appends it to docs/BENCHMARKS.md.

    python bench/env_throughput.py --steps 300 --write
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import time

import numpy as np
from _benchmarks_md import append_to_benchmarks  # bench/ is on sys.path when run as a script

import hanoi_env  # noqa: F401  (sets MUJOCO_GL before robosuite imports mujoco)


def _time_steps(step, n: int, warmup: int, seed: int) -> float:
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-0.3, 0.3, size=(n + warmup, 7)).astype(np.float32)
    for a in actions[:warmup]:
        step(a)
    t = time.perf_counter()
    for a in actions[warmup:]:
        step(a)
    return n / (time.perf_counter() - t)


def stock_stack(cameras: bool, n: int, warmup: int) -> float:
    import robosuite as suite
    from robosuite.controllers import load_composite_controller_config

    env = suite.make(
        "Stack",
        robots="Panda",
        controller_configs=load_composite_controller_config(controller="BASIC", robot="Panda"),
        has_renderer=False,
        has_offscreen_renderer=cameras,
        use_camera_obs=cameras,
        camera_names=["agentview", "robot0_eye_in_hand"],
        camera_heights=256,
        camera_widths=256,
        control_freq=20,
        ignore_done=True,
    )
    env.reset()
    sps = _time_steps(env.step, n, warmup, 0)
    env.close()
    return sps


def hanoi(obs_mode: str, n: int, warmup: int, visual_mesh_faces: int | None = 1500) -> float:
    import gymnasium as gym

    cameras = ("agentview_image", "wrist_image") if obs_mode == "rgb" else ()
    env = gym.make("HanoiRobosuite-v0", n_blocks=3, obs_mode=obs_mode, cameras=cameras, camera_size=256,
                   no_progress_limit=10**9, visual_mesh_faces=visual_mesh_faces).unwrapped
    env.reset(seed=0)
    sps = _time_steps(env.step, n, warmup, 0)
    env.close()
    return sps


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--warmup", type=int, default=30)
    p.add_argument("--write", action="store_true", help="append the table to docs/BENCHMARKS.md")
    args = p.parse_args()
    n, w = args.steps, args.warmup
    stock_cam = stock_stack(True, n, w)
    stock_state = stock_stack(False, n, w)
    ours_rgb = hanoi("rgb", n, w)
    ours_rgb_full_mesh = hanoi("rgb", n, w, visual_mesh_faces=None)
    ours_state = hanoi("state", n, w)
    lines = [
        f"### Environment throughput ({dt.date.today().isoformat()})",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, no GPU, Mesa EGL software rendering; "
        f"load average at the start {os.getloadavg()[0]:.1f} (other work shared the machine). "
        f"Command: `python bench/env_throughput.py --steps {n} --write` ({n} timed steps after {w} warm-up steps, "
        "random actions, 20 Hz control).",
        "",
        "| configuration | steps/s | ratio vs stock |",
        "|---|---|---|",
        f"| robosuite Stack, agentview + eye-in-hand 256x256 | {stock_cam:.1f} | 1.00 |",
        f"| HanoiRobosuite-v0 rgb, agentview + wrist 256x256 | {ours_rgb:.1f} | {ours_rgb / stock_cam:.2f} |",
        f"| same, original robot meshes (`visual_mesh_faces=None`) | {ours_rgb_full_mesh:.1f} | "
        f"{ours_rgb_full_mesh / stock_cam:.2f} |",
        f"| robosuite Stack, no cameras | {stock_state:.1f} | 1.00 |",
        f"| HanoiRobosuite-v0 state mode, no cameras | {ours_state:.1f} | {ours_state / stock_state:.2f} |",
        "",
        "Targets: >= 4x the stock camera throughput, >= 1.5x the stock state-only throughput.",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    if args.write:
        append_to_benchmarks(text)


if __name__ == "__main__":
    main()
