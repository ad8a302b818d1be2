"""Diagnostic: one NSM episode traced against privileged truth (not a timed benchmark).

Runs the NSM agent on one harness episode (same spec, seeds and env as ``hanoi-bench run``)
and prints, at every sub-step hand-over and every ``--every`` steps, the grip site, the
perceived and true position of the moved block and its support, the perception error,
the termination probability and the action. The truth comes from the env's own world
view (``env.unwrapped._world_view()``), which the agent never sees; this script is for
finding out why a skill failed, not for measuring success (use ``hanoi-bench run``).

    MUJOCO_GL=egl python bench/nsm_trace.py --setting hanoi3 --episode 0 [--model DIR] [--every 20]
"""

from __future__ import annotations

import argparse

import numpy as np


def _print_symbolic_state(agent, env, t: int) -> None:
    """Each block's kept and true position and the grounded facts that differ between them."""
    from nsm_agent.world import object_poses

    truth = env.unwrapped._world_view()
    for b in sorted(agent.positions):
        print(f"t={t}   block {b}: kept={np.round(1000 * agent.positions[b]).astype(int).tolist()} "
              f"truth={np.round(1000 * np.asarray(truth.block_pos[b])).astype(int).tolist()}"
              f"{' anchored' if b in agent.tracker.anchors else ''}")
    true_poses = object_poses({b: np.asarray(truth.block_pos[b]) for b in agent.positions}, agent.half,
                              agent.model.areas)
    seen_poses = object_poses(agent.positions, agent.half, agent.model.areas)
    seen, true = agent.model.domain.ground_state(seen_poses), agent.model.domain.ground_state(true_poses)
    print(f"t={t}   facts only perceived: {sorted(map(str, set(seen) - set(true)))}")
    print(f"t={t}   facts only true: {sorted(map(str, set(true) - set(seen)))}")


def main() -> None:
    from hanoi_env.benchmark.agents import AgentRequirements
    from hanoi_env.benchmark.run.runner import EnvConfig
    from hanoi_env.benchmark.settings import episode_specs, get_setting
    from nsm_agent.agent import AgentFailure, NSMAgent

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--setting", default="hanoi3")
    ap.add_argument("--start", default="tower", choices=["tower", "random"])
    ap.add_argument("--episode", type=int, default=0)
    ap.add_argument("--model", default=None)
    ap.add_argument("--every", type=int, default=25, help="also print every N steps (0: hand-overs only)")
    ap.add_argument("--max-steps", type=int, default=6000)
    ap.add_argument("--raw", type=int, nargs=2, metavar=("FROM", "TO"), default=None,
                    help="print every block's single-frame estimate (and which cameras saw it) in steps [FROM, TO)")
    args = ap.parse_args()

    setting = get_setting(args.setting)
    agent = NSMAgent(model=args.model)
    req = AgentRequirements.of(agent)
    env = EnvConfig.for_agent(setting, req).make()
    spec = episode_specs(setting, args.start, args.episode + 1)[args.episode]
    obs, info = env.reset(seed=spec.seed, options=spec.reset_options())
    keys = req.observation_keys()
    agent.reset({k: obs[k] for k in keys}, {**info, "episode_seed": spec.seed})
    print("plan:", agent.episode_record()["plans"][-1]["plan"])
    last = (None, None)
    n_events = 0
    np.set_printoptions(precision=3, suppress=True)
    for t in range(args.max_steps):
        try:
            action = agent.act({k: obs[k] for k in keys})
        except AgentFailure as err:
            print(f"t={t} agent failure: {err}")
            _print_symbolic_state(agent, env, t)
            break
        cur = (getattr(agent, "step_index", None), agent.executor.substep)
        events = agent.episode_record()["events"]
        for e in events[n_events:]:
            print(f"t={t} EVENT {e['event']}: {e['detail']}")
            if e["event"] in ("replan", "reperceive"):
                _print_symbolic_state(agent, env, t)
        n_events = len(events)
        if cur != last or (args.every and t % args.every == 0):
            truth = env.unwrapped._world_view()
            eef = np.asarray(obs["state"][:3], dtype=np.float64)
            mv = agent.moved
            err = {b: 1000 * np.linalg.norm(agent.positions[b] - truth.block_pos[b]) for b in agent.positions}
            rel_true = truth.block_pos[mv] - eef
            rel_seen = agent.positions[mv] - eef
            p_done = agent.executor.done_probability(agent.features(obs["state"])) if agent.executor.substep else 0
            tag = "HANDOVER" if cur != last else "        "
            print(f"t={t} {tag} op={cur[0]} {cur[1]:<11} moved={mv} onto={agent.onto} "
                  f"rel_true={rel_true} rel_seen={rel_seen} aperture={obs['state'][6] - obs['state'][7]:.3f} "
                  f"p_done={p_done:.2f} act={np.asarray(action)[[0, 1, 2, 6]]} "
                  f"err_mm={{{', '.join(f'{b}: {e:.1f}' for b, e in err.items())}}}")
            last = cur
        if args.raw and args.raw[0] <= t < args.raw[1]:
            truth = env.unwrapped._world_view()
            seen = agent.model.perception.perceive(obs["agentview_image"], obs["wrist_image"], obs["state"],
                                                   agent.blocks.values())
            print(f"t={t} raw " + "  ".join(
                f"{b}:{'+'.join(p.seen_by) or '-'} "
                + (f"{1000 * np.linalg.norm(p.position - truth.block_pos[b]):.0f}mm" if p.found else "")
                + f" kept={1000 * np.linalg.norm(agent.positions[b] - truth.block_pos[b]):.0f}mm"
                + f" truth={np.round(1000 * np.asarray(truth.block_pos[b])).astype(int).tolist()}"
                for b, p in seen.items()))
        obs, _, terminated, truncated, step_info = env.step(action)
        if terminated or truncated:
            print(f"t={t} episode over: {step_info.get('termination')} "
                  f"sub-tasks {step_info.get('subtasks_completed')}/{2 * spec.optimal_moves}")
            break
    env.close()


if __name__ == "__main__":
    main()
