"""``python -m hanoi_env.demo``: the scripted expert plays 3-block Hanoi, with pictures.

Writes, under ``--out`` (default ``outputs/demo``): the agentview and wrist frames of the
start state as PNGs, an MP4 of both camera streams with the current command, and
``episodes.jsonl`` with one line per episode (success, sub-tasks, steps, wall time).
Prints what happened, move by move.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from hanoi_env.headless import configure_headless_gl

configure_headless_gl()


def _side_by_side(obs: dict, text: str | None) -> np.ndarray:
    import cv2

    frame = np.concatenate([obs["agentview_image"], obs["wrist_image"]], axis=1).copy()
    if text:
        cv2.putText(frame, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    return frame


def run_demo(out: Path, episodes: int, n_blocks: int, seed: int, video: bool) -> list[dict]:
    import cv2
    import gymnasium as gym

    import hanoi_env  # noqa: F401
    from hanoi_env.expert import ScriptedExpert

    out.mkdir(parents=True, exist_ok=True)
    env = gym.make("HanoiRobosuite-v0", n_blocks=n_blocks, obs_mode="state")
    rows = []
    for ep in range(episodes):
        obs, info = env.reset(seed=seed + ep)
        if ep == 0:
            cv2.imwrite(str(out / "agentview_start.png"), cv2.cvtColor(obs["agentview_image"], cv2.COLOR_RGB2BGR))
            cv2.imwrite(str(out / "wrist_start.png"), cv2.cvtColor(obs["wrist_image"], cv2.COLOR_RGB2BGR))
        print(f"episode {ep} (seed {seed + ep}): {info['initial']} -> {info['goal']}")
        expert = ScriptedExpert.from_reset_info(info)
        writer = None
        if video and ep == 0:
            h, w = obs["agentview_image"].shape[:2]
            writer = cv2.VideoWriter(str(out / "episode0.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 20, (2 * w, h))
        t0, steps, step_info, logged = time.perf_counter(), 0, {}, 0
        terminated = truncated = False
        while not (terminated or truncated):
            action = expert.act(obs)
            obs, _, terminated, truncated, step_info = env.step(action)
            steps += 1
            if writer is not None:
                writer.write(cv2.cvtColor(_side_by_side(obs, step_info["current_command"]), cv2.COLOR_RGB2BGR))
            while logged < len(expert.move_log):
                rec = expert.move_log[logged]
                print(f"  move {rec.move_index + 1}/{len(expert.plan)}: {rec.move.pick_command()} "
                      f"{rec.move.place_command()}  (steps {rec.pick_steps[0]}-{rec.place_steps[1]})")
                logged += 1
            if expert.done and not terminated:
                break
        if writer is not None:
            writer.release()
        row = {
            "episode": ep,
            "seed": seed + ep,
            "success": bool(step_info.get("success")),
            "subtasks_completed": step_info.get("subtasks_completed"),
            "subtasks_total": step_info.get("subtasks_total"),
            "termination": step_info.get("termination"),
            "steps": steps,
            "wall_time_s": round(time.perf_counter() - t0, 2),
        }
        print(f"  -> success={row['success']} sub-tasks {row['subtasks_completed']}/{row['subtasks_total']} "
              f"in {steps} steps, {row['wall_time_s']} s")
        rows.append(row)
    env.close()
    with open(out / "episodes.jsonl", "w") as f:
        for row in rows:
            f.write(json.dumps(row) + "\n")
    print(f"wrote {out}/agentview_start.png, wrist_start.png" + (", episode0.mp4" if video else "") + ", episodes.jsonl")
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("outputs/demo"))
    p.add_argument("--episodes", type=int, default=1)
    p.add_argument("--n-blocks", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-video", action="store_true")
    args = p.parse_args(argv)
    rows = run_demo(args.out, args.episodes, args.n_blocks, args.seed, not args.no_video)
    return 0 if all(r["success"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
