"""Diffusion sub-policy variants: action error on held-out demonstrations (reach-pick).

Cuts the NSM collection's demonstrations into sub-steps (learned domain roles), trains
the reach-pick diffusion policy on the first episodes and samples action chunks for the
frames of the last ones; reports the mean absolute error of the first 8 actions (x, y, z
translation commands) against the demonstrator's, and the same with the observations
shuffled across frames (what a policy that ignores its observation would score). A
gradient-boosted regressor of the next action is the deterministic reference.

    python bench/skill_policy_error.py --dataset data/nsm-50 --iterations 800 --write
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import time
from pathlib import Path

import numpy as np
from _benchmarks_md import append_to_benchmarks  # bench/ is on sys.path when run as a script
from _nsm_data import nsm_collection_missing

VARIANTS = (
    ("MLP 128, epsilon", {"backbone": "mlp", "width": 128, "layers": 3, "prediction": "epsilon"}),
    ("MLP 128, sample (shipped)", {"backbone": "mlp", "width": 128, "layers": 3, "prediction": "sample"}),
    ("MLP 256, sample", {"backbone": "mlp", "width": 256, "layers": 3, "prediction": "sample"}),
)


def main() -> None:
    import torch
    from sklearn.ensemble import HistGradientBoostingRegressor

    from nsm_agent.skills.demonstrations import DemonstrationSet, load_demonstrations
    from nsm_agent.skills.training import SkillTrainingConfig, policy_samples, train_policy
    from nsm_agent.symbolic.learned_domain import learn_domain

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", type=Path, default=Path("data/nsm-50"))
    p.add_argument("--iterations", type=int, default=800)
    p.add_argument("--test-episodes", type=int, default=6)
    p.add_argument("--substep", default="reach_pick")
    p.add_argument("--write", action="store_true")
    args = p.parse_args()
    if nsm_collection_missing(args.dataset):
        return
    demos = load_demonstrations(args.dataset, learn_domain(args.dataset / "node_transitions.json"))
    k = len(demos.demonstrations) - args.test_episodes
    train, test = DemonstrationSet(demos.demonstrations[:k]), DemonstrationSet(demos.demonstrations[k:])
    obs, act = policy_samples(train, args.substep, 4, 16)
    obs_t, act_t = policy_samples(test, args.substep, 4, 16)
    scale = np.abs(act_t[:, :8, :3]).mean(axis=(0, 1))
    rows = []
    for name, diffusion in VARIANTS:
        cfg = SkillTrainingConfig(iterations=args.iterations, diffusion=diffusion)
        t0 = time.perf_counter()
        policy, _ = train_policy(obs, act, cfg, seed=0, substep=args.substep)
        seconds = time.perf_counter() - t0
        o = torch.as_tensor(obs_t, dtype=torch.float32)
        pred = policy.sample(o, generator=torch.Generator().manual_seed(0)).numpy()
        shuffled = policy.sample(o[torch.randperm(len(o), generator=torch.Generator().manual_seed(1))],
                                 generator=torch.Generator().manual_seed(0)).numpy()
        err = np.abs(pred[:, :8, :3] - act_t[:, :8, :3]).mean(axis=(0, 1))
        err_s = np.abs(shuffled[:, :8, :3] - act_t[:, :8, :3]).mean(axis=(0, 1))
        rows.append((name, err, err_s, seconds))
    ref = np.array([np.abs(HistGradientBoostingRegressor(max_iter=300, random_state=0).fit(obs[:, -1], act[:, 0, i])
                           .predict(obs_t[:, -1]) - act_t[:, 0, i]).mean() for i in range(3)])

    def fmt(v):
        return " / ".join(f"{x:.3f}" for x in v)

    table = ["| policy | MAE x / y / z | with shuffled observations | training (s) |", "|---|---|---|---|"]
    table += [f"| {n} | {fmt(e)} | {fmt(s)} | {t:.0f} |" for n, e, s, t in rows]
    table.append(f"| gradient boosting, next action only (deterministic reference) | {fmt(ref)} | | |")
    text = (
        f"### NSM skills: diffusion policy variants ({dt.date.today().isoformat()})\n\n"
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, no GPU; load average at the start "
        f"{os.getloadavg()[0]:.1f}. Command: `python bench/skill_policy_error.py --dataset {args.dataset} "
        f"--iterations {args.iterations} --write`. Sub-step `{args.substep}`: trained on {k} demonstrations "
        f"({len(obs)} frames), tested on the last {args.test_episodes} ({len(obs_t)} frames); mean absolute error "
        f"of the first 8 sampled actions (7 DDIM steps) against the demonstrator's; the demonstrator's mean "
        f"|action| is {fmt(scale)}.\n\n" + "\n".join(table) + "\n"
    )
    print(text)
    if args.write:
        append_to_benchmarks(text)


if __name__ == "__main__":
    main()
