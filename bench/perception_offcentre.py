"""NSM perception error against how far a start stack lies off its area's centre (diagnostic).

Blocks 20-23 mm off their area's centre (a start tower off along x, the agentview camera's
depth axis, or a block dragged along y by a grasp of the block on it) can be perceived
24-28 mm off, enough to fail a game. This bench measures that on seeded random starts: for
every block agentview sees, the 3-D error of a model's perception (the trees' estimate) and of
its camera prior alone (``nsm_agent.perception.geometry``), binned by the block's xy distance
from its area's centre. Position noise is the environment's (Gaussian per stack, truncated at
2.5 cm); ``--noise 0.015`` puts more stacks far off than the protocol's 0.01.

    MUJOCO_GL=egl python bench/perception_offcentre.py [--model DIR] --states 40 --noise 0.015 --write
"""

from __future__ import annotations

import argparse
import datetime as dt
import itertools
import os
import platform
import time

import numpy as np
from _benchmarks_md import append_to_benchmarks  # bench/ is on sys.path when run as a script

BINS_MM = (0, 5, 10, 15, 20, 36)


def _row(label: str, err: np.ndarray, err_x: np.ndarray, err_y: np.ndarray, prior: np.ndarray) -> str:
    if len(err) == 0:
        return f"| {label} | 0 | - | - | - | - | - |"
    return (f"| {label} | {len(err)} | {np.median(err):.1f} | {np.percentile(err, 95):.1f} | {err.max():.1f} | "
            f"{np.median(np.abs(err_x)):.1f} / {np.median(np.abs(err_y)):.1f} | {np.median(prior):.1f} |")


def main() -> None:
    import gymnasium as gym
    from tqdm import tqdm

    import hanoi_env  # noqa: F401
    from nsm_agent.model import NSMModel
    from nsm_agent.perception.model import frame_features

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", default=None, help="model directory (default: the shipped one)")
    p.add_argument("--states", type=int, default=40, help="random starts per block count")
    p.add_argument("--noise", type=float, default=0.015, help="the env's position_noise_std (m)")
    p.add_argument("--seed", type=int, default=7000)
    p.add_argument("--write", action="store_true", help="append the table to docs/BENCHMARKS.md")
    args = p.parse_args()

    model = NSMModel.load(args.model)
    perception = model.perception
    areas = {name: np.asarray(a["position"][:2]) for name, a in model.areas.items()}
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    offset, err, err_x, err_y, prior_err = [], [], [], [], []
    for n in (3, 4, 5):
        env = gym.make("HanoiRobosuite-v0", n_blocks=n, init="random", obs_mode="rgb",
                       position_noise_std=args.noise).unwrapped
        for k in tqdm(range(args.states), desc=f"{n} blocks", unit="state"):
            obs, info = env.reset(seed=args.seed + 1000 * n + k)
            ids, X = frame_features(obs["agentview_image"], obs["wrist_image"], obs["state"], info["blocks"])
            truth = env._world_view().block_pos  # privileged: this is a measurement, not an agent
            if not len(X):
                continue
            estimate, prior = perception.predict(X), perception.prior.transform(X)
            for row, (bid, cameras) in enumerate((bid, cameras) for bid, cameras in ids if cameras):
                if "agentview" not in cameras:
                    continue
                t = np.asarray(truth[bid])
                area = min(areas, key=lambda a: np.linalg.norm(areas[a] - t[:2]))
                e = estimate[row] - t
                offset.append(np.linalg.norm(t[:2] - areas[area]))
                err.append(np.linalg.norm(e))
                err_x.append(e[0])
                err_y.append(e[1])
                prior_err.append(np.linalg.norm(prior[row] - t))
        env.close()
    offset, err, err_x, err_y, prior_err = (np.array(v) * 1000 for v in (offset, err, err_x, err_y, prior_err))
    rows = ["| xy distance from the area centre (mm) | blocks | median error (mm) | 95th percentile | max | "
            "median abs x / y error | prior alone, median |", "|---|---|---|---|---|---|---|"]
    for lo, hi in itertools.pairwise(BINS_MM):
        m = (offset >= lo) & (offset < hi)
        rows.append(_row(f"{lo}-{hi}", err[m], err_x[m], err_y[m], prior_err[m]))
    rows.append(_row("all", err, err_x, err_y, prior_err))
    text = (
        f"### NSM perception off the area centres ({dt.date.today().isoformat()})\n\n"
        f"Machine: {platform.machine()}, {os.cpu_count()} cores; load average at the start {load:.1f}. "
        f"Command: `python bench/perception_offcentre.py --states {args.states} --noise {args.noise}"
        f"{' --model ' + args.model if args.model else ''} --write`. Model: {model.directory}. Seeded random starts "
        f"of 3, 4 and 5 blocks (seeds {args.seed}+1000n+k), position noise {args.noise} m per stack (truncated at "
        f"25 mm); every block agentview sees at the first frame, binned by its xy distance from the nearest "
        f"area's centre (x is the agentview camera's depth axis). {time.perf_counter() - t0:.0f} s.\n\n"
        + "\n".join(rows) + "\n"
    )
    print(text)
    if args.write:
        append_to_benchmarks(text)


if __name__ == "__main__":
    main()
