"""Success rate and steps per move of the scripted expert, over seeded episodes.

Settings: 3- and 4-block Hanoi, from the standard tower and from random valid
configurations, ``position_noise_std=0.01``; state mode without cameras (the expert reads
privileged poses; cameras do not change the physics). Episode ``k`` of a setting uses
reset seed ``k``. Results stream to a JSONL file (``--out``), so an interrupted run
resumes where it stopped.

    python bench/expert_success.py --episodes 100 --workers 2 --write
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import multiprocessing as mp
import os
import platform
import time
from pathlib import Path

from _benchmarks_md import append_to_benchmarks  # bench/ is on sys.path when run as a script

SETTINGS = [(3, "tower"), (3, "random"), (4, "tower"), (4, "random")]


def run_episode(job: tuple[int, str, int]) -> dict:
    import gymnasium as gym

    import hanoi_env  # noqa: F401
    from hanoi_env.expert import ScriptedExpert

    n, init, seed = job
    env = gym.make("HanoiRobosuite-v0", n_blocks=n, init=init, obs_mode="state", cameras=(),
                   position_noise_std=0.01).unwrapped
    obs, info = env.reset(seed=seed)
    expert = ScriptedExpert.from_reset_info(info)
    t0, steps, si = time.perf_counter(), 0, {}
    terminated = truncated = False
    while not (terminated or truncated):
        obs, _, terminated, truncated, si = env.step(expert.act(obs))
        steps += 1
        if expert.done:
            break
    env.close()
    moves = len(expert.plan)
    return {"n_blocks": n, "init": init, "seed": seed, "success": bool(si.get("success")), "steps": steps,
            "moves": moves, "termination": si.get("termination"), "subtasks": si.get("subtasks_completed"),
            "subtasks_total": si.get("subtasks_total"), "seconds": round(time.perf_counter() - t0, 2)}


def main() -> None:
    from tqdm import tqdm

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--out", type=Path, default=Path("outputs/bench/expert_success.jsonl"))
    p.add_argument("--write", action="store_true", help="append the table to docs/BENCHMARKS.md")
    p.add_argument("--table-only", action="store_true", help="run nothing; tabulate what --out already holds")
    args = p.parse_args()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    done = {}
    if args.out.exists():
        for line in args.out.read_text().splitlines():
            r = json.loads(line)
            done[(r["n_blocks"], r["init"], r["seed"])] = r
    jobs = [(n, init, s) for n, init in SETTINGS for s in range(args.episodes) if (n, init, s) not in done]
    if args.table_only:
        jobs = []
    t0 = time.perf_counter()
    with open(args.out, "a") as f, tqdm(total=len(jobs), desc="expert episodes") as bar:
        if args.workers > 1:
            pool = mp.get_context("spawn").Pool(args.workers)
            results = pool.imap_unordered(run_episode, jobs)
        else:
            pool, results = None, map(run_episode, jobs)
        for r in results:
            done[(r["n_blocks"], r["init"], r["seed"])] = r
            f.write(json.dumps(r) + "\n")
            f.flush()
            bar.update(1)
        if pool is not None:
            pool.close()
    elapsed = time.perf_counter() - t0
    lines = [
        f"### Scripted expert success ({dt.date.today().isoformat()})",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, no GPU (shared with other work during the run). "
        f"Command: `python bench/expert_success.py --episodes {args.episodes} --workers {args.workers} --write` "
        f"({elapsed / 60:.1f} min for the episodes run in this invocation). "
        f"position_noise_std = 0.01 m, seeds 0..{args.episodes - 1}; "
        "a row with fewer episodes than that was cut short by the session's time.",
        "",
        "| blocks | start | episodes | success | mean steps per move | failures (termination) |",
        "|---|---|---|---|---|---|",
    ]
    for n, init in SETTINGS:
        rows = [r for (rn, ri, s), r in done.items() if rn == n and ri == init and s < args.episodes]
        if not rows:
            continue
        ok = [r for r in rows if r["success"]]
        spm = sum(r["steps"] for r in ok) / max(1, sum(r["moves"] for r in ok))
        fails = {}
        for r in rows:
            if not r["success"]:
                fails[r["termination"]] = fails.get(r["termination"], 0) + 1
        lines.append(f"| {n} | {init} | {len(rows)} | {100 * len(ok) / len(rows):.1f}% | {spm:.0f} | {fails or '-'} |")
    lines += ["", "Target: at least 99% in every row.", ""]
    text = "\n".join(lines)
    print(text)
    if args.write:
        append_to_benchmarks(text)


if __name__ == "__main__":
    main()
