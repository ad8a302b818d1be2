"""Accuracy and cost of the NSM's block perception (nsm_agent.perception), held-out frames.

Trains :class:`nsm_agent.perception.BlockPerception` on the first episodes of an NSM
collection (``hanoi-env collect --preset nsm-50``; per-frame ``label.block_pos``) and
measures the 3-D error on the remaining episodes' frames, split into blocks at rest
(not grasped) and held blocks, per block id; then the per-frame compute time of
``perceive`` (segmentation of both images + regression) on raw frames.

    python bench/perception_accuracy.py --dataset data/nsm-50 --test-episodes 10 --write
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


def _stats(err_mm: np.ndarray) -> str:
    if len(err_mm) == 0:
        return "- | - | 0"
    return f"{np.median(err_mm):.1f} | {np.percentile(err_mm, 95):.1f} | {len(err_mm)}"


def main() -> None:
    from tqdm import tqdm

    from nsm_agent.perception import BlockPerception, NSMDataset, episode_samples

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", type=Path, default=Path("data/nsm-50"))
    p.add_argument("--test-episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--write", action="store_true", help="append the table to docs/BENCHMARKS.md")
    args = p.parse_args()
    if nsm_collection_missing(args.dataset):
        return

    ds = NSMDataset(args.dataset)
    n = len(ds)
    test = list(range(n - args.test_episodes, n))
    t0 = time.perf_counter()
    parts = {"train": ([], [], []), "test": ([], [], [])}
    frames = []
    for i in tqdm(range(n), desc="decode + segment", unit="ep"):
        ep = ds.episode(i)
        X, Y, meta = episode_samples(ep, ds.blocks)
        part = parts["test" if i in test else "train"]
        part[0].append(X), part[1].append(Y), part[2].extend(meta)
        if i in test and len(frames) < 200:
            frames.extend(
                (ep.agentview[t], ep.wrist[t], ep.state[t], ep.present[t]) for t in range(0, len(ep.state), 5)
            )
    prep_s = time.perf_counter() - t0
    Xtr, Ytr = np.concatenate(parts["train"][0]), np.concatenate(parts["train"][1])
    Xte, Yte = np.concatenate(parts["test"][0]), np.concatenate(parts["test"][1])
    t1 = time.perf_counter()
    model = BlockPerception().fit(Xtr, Ytr, seed=args.seed)
    fit_s = time.perf_counter() - t1
    err = np.linalg.norm(model.predict(Xte) - Yte, axis=1) * 1000
    meta = parts["test"][2]
    held = np.array([m[1] for m in meta])
    ids = np.array([m[0] for m in meta])

    blocks = [ds.blocks[b] for b in range(1, 6)]
    times = []
    for agent, wrist, state, present in frames:
        spec = [b for b in blocks if present[int(b["id"]) - 1]]
        t = time.perf_counter()
        model.perceive(agent, wrist, state, spec)
        times.append(time.perf_counter() - t)
    times_ms = np.array(times) * 1000

    rows = ["| blocks | median error (mm) | 95th percentile (mm) | samples |", "|---|---|---|---|"]
    rows.append(f"| at rest, all | {_stats(err[~held])} |")
    rows.append(f"| held, all | {_stats(err[held])} |")
    for b in sorted(set(ids.tolist())):
        rows.append(f"| at rest, block {b} ({ds.blocks[b]['colour']}) | {_stats(err[~held & (ids == b)])} |")
        rows.append(f"| held, block {b} ({ds.blocks[b]['colour']}) | {_stats(err[held & (ids == b)])} |")
    table = "\n".join(rows)
    load = os.getloadavg()[0]
    text = (
        f"### NSM perception accuracy ({dt.date.today().isoformat()})\n\n"
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, no GPU; load average at the start {load:.1f}. "
        f"Command: `python bench/perception_accuracy.py --dataset {args.dataset}"
        f" --test-episodes {args.test_episodes} --write`. "
        f"Trained on episodes 0-{n - args.test_episodes - 1} of `{args.dataset}` ({len(Xtr)} block-frames), "
        f"tested on episodes {n - args.test_episodes}-{n - 1} ({len(Xte)} block-frames; frames where neither camera "
        f"shows a block are left out: the perception reports those blocks missing). Decode + segmentation "
        f"{prep_s:.0f} s, fit {fit_s:.0f} s. Targets at rest: median <= 5 mm, 95th percentile <= 10 mm.\n\n"
        f"{table}\n\n"
        f"`perceive` per frame (both 256x256 images, segmentation + regression, {len(times_ms)} held-out frames): "
        f"median {np.median(times_ms):.1f} ms, 95th percentile {np.percentile(times_ms, 95):.1f} ms.\n"
    )
    print(text)
    print(json.dumps({
        "rest_median_mm": float(np.median(err[~held])),
        "rest_p95_mm": float(np.percentile(err[~held], 95)),
        "held_median_mm": float(np.median(err[held])) if held.any() else None,
    }))
    if args.write:
        append_to_benchmarks(text)


if __name__ == "__main__":
    main()
