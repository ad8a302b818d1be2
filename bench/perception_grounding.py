"""Perception + learned grounding against the true symbolic start state, 3/4/5 blocks.

Trains the NSM's perception on an NSM collection (3-block scenes only) and learns the
domain from its node-transition file; then, for seeded random start states of 3, 4 and 5
blocks (position noise 1 cm, ``obs_mode="rgb"``, both cameras), perceives the blocks from
the two first images and the proprioception, grounds the learned predicates on the
perceived poses (areas: their poses recorded in the node-transition file) and compares the
facts with those grounded on the simulator's true poses (the grounder itself is verified
against the detector's state on 4x3 and 5x3 graphs). Target: >= 99 % identical states.

    python bench/perception_grounding.py --dataset data/nsm-50 --states 100 --write
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
from _benchmarks_md import append_to_benchmarks  # bench/ is on sys.path when run as a script
from _nsm_data import nsm_collection_missing


def main() -> None:
    import gymnasium as gym
    from tqdm import tqdm

    import hanoi_env  # noqa: F401
    from nsm_agent.perception import BlockPerception, NSMDataset, dataset_samples
    from nsm_agent.symbolic.learned_domain import learn_domain

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", type=Path, default=Path("data/nsm-50"))
    p.add_argument("--states", type=int, default=100, help="start states per block count")
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--write", action="store_true")
    args = p.parse_args()
    if nsm_collection_missing(args.dataset):
        return

    ds = NSMDataset(args.dataset)
    load = os.getloadavg()[0]
    X, Y, meta = dataset_samples(ds, tqdm(range(len(ds)), desc="perception data", unit="ep"))
    trained_ids = sorted({int(m[0]) for m in meta})
    model = BlockPerception().fit(X, Y)
    node_file = args.dataset / "node_transitions.json"
    learned = learn_domain(node_file)
    nodes = json.loads(node_file.read_text())
    areas = {k: v for k, v in nodes["graphs"][0]["nodes"][0]["objects"].items() if v["kind"] == "area"}

    rows, failures = [], []
    for n in (3, 4, 5):
        env = gym.make("HanoiRobosuite-v0", n_blocks=n, init="random", obs_mode="rgb").unwrapped
        ok = 0
        errs = []
        for k in tqdm(range(args.states), desc=f"{n} blocks", unit="state"):
            seed = args.seed + 1000 * n + k
            obs, info = env.reset(seed=seed)
            seen = model.perceive(obs["agentview_image"], obs["wrist_image"], obs["state"], info["blocks"])
            sc = env.scene
            truth, perceived = dict(areas), dict(areas)
            missing = False
            for b in info["blocks"]:
                name, half = b["name"], [b["half_size"]] * 3
                true_pos = np.array(sc.sim.data.body_xpos[sc.block_body_ids[b["id"]]])
                truth[name] = {"kind": "block", "position": true_pos.tolist(), "half_size": half}
                pb = seen[b["id"]]
                if not pb.found:
                    missing = True
                    continue
                errs.append(float(np.linalg.norm(pb.position - true_pos)))
                perceived[name] = {"kind": "block", "position": pb.position.tolist(), "half_size": half}
            same = not missing and learned.ground_state(perceived) == learned.ground_state(truth)
            ok += same
            if not same:
                failures.append({"n_blocks": n, "seed": seed, "initial": info["initial"], "missing": missing})
        env.close()
        e = np.array(errs) * 1000
        rows.append((n, args.states, ok, float(np.median(e)), float(np.percentile(e, 95))))
    table = ["| blocks | start states | identical symbolic state | median 3-D error (mm) | 95th percentile (mm) |",
             "|---|---|---|---|---|"]
    table += [f"| {n} | {m} | {ok} ({100 * ok / m:.1f} %) | {med:.1f} | {p95:.1f} |" for n, m, ok, med, p95 in rows]
    text = (
        f"### NSM perception + grounding of start states ({dt.date.today().isoformat()})\n\n"
        f"Machine: {platform.machine()}, {os.cpu_count()} cores; load average at the start {load:.1f}. "
        f"Command: `python bench/perception_grounding.py --dataset {args.dataset} --states {args.states} --write`. "
        f"Perception trained on all {len(ds)} episodes of `{args.dataset}` (3-block scenes; blocks "
        f"{', '.join(map(str, trained_ids))} appear in them); random valid starts, 1 cm noise, seeds "
        f"{args.seed}+1000n+k; 4- and 5-block scenes never appear in training. Target >= 99 %.\n\n"
        + "\n".join(table) + "\n"
        + (f"\nFailures: {json.dumps(failures[:10])}\n" if failures else "")
    )
    print(text)
    if args.write:
        append_to_benchmarks(text)


if __name__ == "__main__":
    t = time.perf_counter()
    main()
    print(f"{time.perf_counter() - t:.0f} s")
