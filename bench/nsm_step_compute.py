"""Per-step compute of the NSM agent (perception + skills), median target <= 10 ms.

Plays seeded individual moves (3 blocks, ``obs_mode="rgb"``, both 256x256 cameras) with
the NSM agent and times each ``act()`` call (perception of every block in both images,
skill features, termination classifier, and every 8th step a DDIM-sampled action chunk),
and separately the perception alone on the same frames, and as the baseline in the same run
the perception with scikit-learn's own ``predict`` for its trees (the path before
:mod:`nsm_agent.forest`; same numbers, checked per frame). The env's own step (physics and
rendering) is excluded. Torch and OpenMP threads as the agent sets them.

    python bench/nsm_step_compute.py --model packages/nsm-agent/src/nsm_agent/models/default --episodes 3 --write
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import random
import time
from pathlib import Path

import numpy as np
from _benchmarks_md import append_to_benchmarks  # bench/ is on sys.path when run as a script


def main() -> None:
    import gymnasium as gym
    from tqdm import tqdm

    import hanoi_env  # noqa: F401
    from hanoi_env.task import sample_configuration
    from nsm_agent.agent import NSMAgent
    from nsm_agent.model import resolve_model_dir
    from nsm_agent.perception.model import frame_features
    from nsm_agent.threads import single_openmp_thread

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, default=None, help="model directory (default: the shipped one)")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--max-steps", type=int, default=400, help="per episode")
    p.add_argument("--seed", type=int, default=500)
    p.add_argument("--write", action="store_true")
    args = p.parse_args()
    model = resolve_model_dir(args.model)
    if NSMAgent.availability(str(model)) is not None:
        print(f"skipped: {NSMAgent.availability(str(model))}")
        return

    agent = NSMAgent(model=str(model))
    env = gym.make("HanoiRobosuite-v0", n_blocks=3, obs_mode="rgb").unwrapped
    keys = ("agentview_image", "wrist_image", "state")
    act_ms, perceive_ms, sklearn_ms = [], [], []
    perception = agent.model.perception

    def perceive_with_sklearn(view, blocks):
        """The perception as it ran before nsm_agent.forest: segmentation, then each tree by scikit-learn."""
        _, X = frame_features(view["agentview_image"], view["wrist_image"], view["state"], blocks)
        Z, base = perception._inputs(X)
        with single_openmp_thread():
            return base + np.stack([r.predict(Z) for r in perception.regressors], axis=1)

    for k in tqdm(range(args.episodes), desc="episodes", unit="ep"):
        seed = args.seed + k
        rng = random.Random(seed)
        initial = sample_configuration(tuple(sorted(rng.sample([1, 2, 3, 4], 3))), rng)
        goal = initial.apply(rng.choice(list(initial.legal_moves())))
        obs, info = env.reset(seed=seed, options={"initial": initial.to_mapping(), "goal": goal.to_mapping()})
        agent.reset({key: obs[key] for key in keys}, {**info, "episode_seed": seed})
        for _ in range(args.max_steps):
            view = {key: obs[key] for key in keys}
            t = time.perf_counter()
            reference = perceive_with_sklearn(view, info["blocks"])
            t0 = time.perf_counter()
            perceived = perception.perceive(view["agentview_image"], view["wrist_image"], view["state"],
                                            info["blocks"])
            t1 = time.perf_counter()
            positions = np.array([b.position for b in perceived.values() if b.found])
            if not np.array_equal(positions, reference):
                raise SystemExit(f"perception differs from scikit-learn's predict at episode {k}, step {len(act_ms)}")
            sklearn_ms.append(1000 * (t0 - t))
            action = agent.act(view)
            t2 = time.perf_counter()
            perceive_ms.append(1000 * (t1 - t0))
            act_ms.append(1000 * (t2 - t1))
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
    env.close()
    a, q, r = np.array(act_ms), np.array(perceive_ms), np.array(sklearn_ms)
    text = (
        f"### NSM agent per-step compute ({dt.date.today().isoformat()})\n\n"
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, no GPU; load average at the start "
        f"{os.getloadavg()[0]:.1f}. Command: `python bench/nsm_step_compute.py --episodes {args.episodes} --write` "
        f"(model `{model}`). {len(a)} control steps of {args.episodes} individual moves (3 blocks, both 256x256 "
        "cameras); env step excluded. Target: median <= 10 ms.\n\n"
        "| | median (ms) | 95th percentile (ms) | mean (ms) |\n|---|---|---|---|\n"
        f"| `act()` (perception + features + termination + policy) | {np.median(a):.1f} | {np.percentile(a, 95):.1f} "
        f"| {a.mean():.1f} |\n"
        f"| perception alone | {np.median(q):.1f} | {np.percentile(q, 95):.1f} | {q.mean():.1f} |\n"
        f"| perception alone, trees by scikit-learn's `predict` (baseline, same frames, same positions) "
        f"| {np.median(r):.1f} | {np.percentile(r, 95):.1f} | {r.mean():.1f} |\n"
    )
    print(text)
    if args.write:
        append_to_benchmarks(text)


if __name__ == "__main__":
    main()
