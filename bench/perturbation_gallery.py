"""One agentview frame per perturbation beside the unperturbed one (docs image).

The same 3-block episode (reset seed ``--seed``) under each kind of
:mod:`hanoi_env.perturbations` at magnitude 1, taken at the step a push happens for ``push``
(plus 15 steps, so the pushed block is seen moving) and at the reset for the others.

    python bench/perturbation_gallery.py --out docs/RESULTS_files/perturbations.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def frame(kind: str | None, seed: int, size: int) -> np.ndarray:
    import gymnasium as gym

    import hanoi_env  # noqa: F401

    env = gym.make("HanoiRobosuite-v0", n_blocks=3, obs_mode="rgb", camera_size=size, max_episode_steps=-1,
                   illegal_move="allow", perturbation=kind)
    try:
        obs, info = env.reset(seed=seed, options={"initial": {"left": [3, 2], "middle": [1]},
                                                  "goal": {"right": [3, 2, 1]}})
        if kind == "push":
            idle = np.array([0, 0, 0, 0, 0, 0, -1], np.float32)
            for _ in range(info["perturbation"]["push_step"] + 15):
                obs, *_ = env.step(idle)
        return obs["agentview_image"]
    finally:
        env.close()


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hanoi_env.perturbations import KINDS

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--seed", type=int, default=1_000_000)
    p.add_argument("--size", type=int, default=256)
    args = p.parse_args()
    kinds = [None, *KINDS]
    fig, axes = plt.subplots(3, 3, figsize=(9, 9.6))
    for ax, kind in zip(axes.ravel(), kinds, strict=True):
        ax.imshow(frame(kind, args.seed, args.size))
        ax.set_title(kind or "unperturbed", fontsize=10)
        ax.axis("off")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=80)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
