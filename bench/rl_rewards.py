"""RL from state on the Individual Move with each reward mode: does a learner get anywhere?

Stable-Baselines3 SAC (or PPO) on ``HanoiRobosuite-v0`` with ``n_blocks=1, task="move",
obs_mode="state"`` (nothing rendered; the observation flattened: proprioception and the
block's pose), one process per reward mode, all started together and each given the same
wall-clock budget and seed. Every ``--eval-every`` environment steps the policy plays
``--eval-episodes`` deterministic episodes on evaluation seeds (10,000 + i, never trained on);
their success rate (the detector's) and sparse return go to ``OUT/<mode>.jsonl`` as they
come, with the model checkpoint beside it, so a crashed run keeps every point and
``--resume`` continues from the last checkpoint (SAC's replay buffer included). The plot
shows success rate against environment steps for every mode: the sparse reward, the
paper's, is the baseline. A mode ending in ``+demos`` (SAC only, e.g. ``dense+demos``) starts
its replay buffer with ``--demos`` scripted-expert episodes (seeds 20,000 + i), as SACfD and
RLPD start from demonstrations: labelled as such, since it is no longer RL from scratch. The
prefill's time is inside the mode's budget; its transitions are not in "environment steps".
With ``--demo-share F`` every SAC batch draws the fraction F of its transitions from the
demonstrations and the rest from the agent's own (RLPD's symmetric sampling at F = 0.5);
without it, demonstrations are sampled like any other transition. ``--reward-scale`` multiplies
the training reward (not the evaluation's, which is the sparse detector count), the scale the
SAC paper tunes per task. ``--bc-weight W`` adds, in the ``+demos`` modes, a behaviour-cloning
step of the actor on the demonstrations after every environment step (Nair et al. 2018's loss
with its Q-filter): an RL learner helped by imitation, labelled so. ``--eval-seed`` moves the
evaluation seeds: development runs use their own (e.g. 30,000), so the reported figures stay on
seeds no one tuned on. ``--bc-pretrain-steps N`` fits the actor to the demonstrations by
behaviour cloning before any RL (its policy is evaluated at step 0, a column of its own) and lets
it act from the first step; ``--bc-scale q`` puts the ``--bc-weight`` term on the scale of SAC's
actor loss; ``--ent-coef`` sets SAC's entropy coefficient (a cloned policy's spread is small,
and SAC's automatic coefficient starts at 1).

    python bench/rl_rewards.py --minutes 30 --out outputs/rl-rewards --plot docs/RESULTS_files/rl_rewards.png --write
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import multiprocessing as mp
import os
import platform
import subprocess
import time
from pathlib import Path

import numpy as np
from stable_baselines3.common.buffers import ReplayBuffer

MODES = ("sparse", "dense", "normalized_dense")
DEMOS_SUFFIX = "+demos"  # e.g. "dense+demos": the replay buffer starts with scripted-expert episodes
EVAL_SEED = 10_000
DEMO_SEED = 20_000  # the prefilled expert episodes' seeds: neither trained-on resets nor evaluation's
EPISODE_STEPS = 400  # a 1-block move takes the scripted expert about 200 steps
ACTION_CLIP = 0.97  # demonstrated actions' bound for the behaviour-cloning likelihood (atanh(1) is infinite)
Q_FILTER_AFTER = 2_000  # environment steps before the critic's judgement filters behaviour cloning


def make_env(mode: str, reward_scale: float = 1.0):
    import gymnasium as gym

    import hanoi_env  # noqa: F401

    env = gym.make("HanoiRobosuite-v0", n_blocks=1, task="move", obs_mode="state", reward_mode=mode,
                   max_episode_steps=EPISODE_STEPS)
    env = gym.wrappers.FlattenObservation(env)
    return env if reward_scale == 1.0 else gym.wrappers.TransformReward(env, lambda r: reward_scale * r)


class DemoMixReplayBuffer(ReplayBuffer):
    """SB3's ``ReplayBuffer`` with the demonstrations kept apart at its start: once
    ``mark_demonstrations()`` has been called after the prefill, each batch takes
    ``demo_share`` of its samples from them and the rest from the agent's transitions (RLPD,
    Ball et al. 2023, samples half and half; None: uniformly over all, as SB3's buffer does).
    Written here because SB3 has no such buffer; the demonstrations are never overwritten in a
    bench run (1M transitions)."""

    def __init__(self, *args, demo_share: float | None = 0.5, **kwargs):
        super().__init__(*args, **kwargs)
        if demo_share is not None and not 0.0 <= demo_share <= 1.0:
            raise ValueError(f"demo_share must be in [0, 1] (or None: uniform sampling), got {demo_share}")
        self.demo_share, self.n_demos = demo_share, 0

    def mark_demonstrations(self) -> None:
        """The transitions added so far are the demonstrations."""
        self.n_demos = self.pos

    def sample(self, batch_size, env=None):
        online = self.pos - self.n_demos
        if self.demo_share is None or self.full or self.n_demos == 0 or online <= 0:
            return super().sample(batch_size, env=env)
        k = round(self.demo_share * batch_size)
        inds = np.concatenate([np.random.randint(0, self.n_demos, size=k),
                               np.random.randint(self.n_demos, self.pos, size=batch_size - k)])
        return self._get_samples(inds, env=env)


def evaluate(model, env, episodes: int, eval_seed: int = EVAL_SEED) -> tuple[float, float, float]:
    """Success rate, mean sparse return (sub-tasks) and mean steps over seeded episodes."""
    successes, subtasks, steps = 0, 0, 0
    for i in range(episodes):
        obs, _ = env.reset(seed=eval_seed + i)
        done, info, n = False, {}, 0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            done, n = terminated or truncated, n + 1
        successes += int(info["success"])
        subtasks += info["subtasks_completed"]
        steps += n
    return successes / episodes, subtasks / episodes, steps / episodes


def prefill_with_expert(model, env, episodes: int) -> int:
    """Add ``episodes`` scripted-expert episodes (seeds DEMO_SEED + i, the run's reward mode) to
    SAC's replay buffer before learning, as SACfD / RLPD-style learners start from demonstrations.
    The demonstrations stay in the buffer (1M transitions, never overwritten in a 30-min run).
    Returns the transitions added."""
    import gymnasium as gym

    from hanoi_env.expert import ScriptedExpert

    dict_space = env.unwrapped.observation_space  # the dict space FlattenObservation flattens
    added = 0
    for i in range(episodes):
        obs, info = env.reset(seed=DEMO_SEED + i)
        expert = ScriptedExpert.from_reset_info(info)
        done = False
        while not done:
            action = np.clip(expert.act(gym.spaces.unflatten(dict_space, obs)), -1.0, 1.0).astype(np.float32)
            next_obs, reward, terminated, truncated, step_info = env.step(action)
            done = terminated or truncated
            # done=terminated: a truncated demonstration still bootstraps from its last state
            model.replay_buffer.add(obs[None], next_obs[None], action[None], np.array([reward]),
                                    np.array([terminated]), [step_info])
            obs, added = next_obs, added + 1
    return added


def behaviour_cloning_step(model, weight: float, batch_size: int = 256, q_filter: bool = True,
                           q_scaled: bool = False) -> None:
    """One gradient step of the SAC actor towards the demonstrations' actions: ``weight`` x the
    squared error of its deterministic action on a batch of demonstrated states, counted only
    where the critic rates the demonstrated action above the actor's own (the Q-filter). This
    is the behaviour-cloning loss with Q-filter of Nair et al. 2018 ("Overcoming exploration in
    reinforcement learning with demonstrations", block stacking from sparse rewards), taken
    here as an extra actor step after each environment step, since SB3's SAC has no such term.
    ``q_filter=False`` (before the critic has learned anything) imitates every sample.
    ``q_scaled``: the loss is also multiplied by the batch's mean ``|Q|`` of the demonstrated
    actions (detached), so its gradient is on the scale of SAC's own actor loss (-Q), in the
    manner of TD3+BC's normalisation (Fujimoto & Gu 2021): the two steps share one Adam
    optimiser, whose second-moment estimate the larger gradient otherwise dominates."""
    import torch

    buf = model.replay_buffer
    data = buf._get_samples(np.random.randint(0, buf.n_demos, size=batch_size))
    action = model.actor(data.observations, deterministic=True)
    error = ((action - data.actions) ** 2).sum(dim=1)
    if q_filter or q_scaled:
        with torch.no_grad():
            q_demo = torch.cat(model.critic(data.observations, data.actions), dim=1).min(dim=1).values
    if q_filter:
        with torch.no_grad():
            q_actor = torch.cat(model.critic(data.observations, action.detach()), dim=1).min(dim=1).values
        error = error * (q_demo > q_actor).float()
    loss = weight * error.mean()
    if q_scaled:
        loss = loss * q_demo.abs().mean()
    model.actor.optimizer.zero_grad()
    loss.backward()
    model.actor.optimizer.step()


def behaviour_cloning_pretrain(model, steps: int, batch_size: int = 256) -> float:
    """``steps`` gradient steps of the SAC actor alone on the demonstrations before any RL:
    the negative log-likelihood of the demonstrated actions under its squashed Gaussian, so
    both its mean and its spread are fitted (a mean-only fit would leave SAC's initial spread,
    a standard deviation of 1 before the tanh, to explore with). Demonstrated actions are
    clipped to +-ACTION_CLIP first: the expert's gripper commands are +-1, whose atanh is
    infinite. Returns the last batch's loss."""
    import torch

    buf, actor = model.replay_buffer, model.actor
    loss = torch.zeros(())
    for _ in range(steps):
        data = buf._get_samples(np.random.randint(0, buf.n_demos, size=batch_size))
        mean, log_std, kwargs = actor.get_action_dist_params(data.observations)
        dist = actor.action_dist.proba_distribution(mean, log_std, **kwargs)
        loss = -dist.log_prob(data.actions.clamp(-ACTION_CLIP, ACTION_CLIP)).mean()
        actor.optimizer.zero_grad()
        loss.backward()
        actor.optimizer.step()
    return float(loss.detach())


def train(mode: str, algo: str, seconds: float, seed: int, eval_every: int, eval_episodes: int, out: Path,
          resume: bool, demos: int = 0, demo_share: float | None = None, reward_scale: float = 1.0,
          eval_seed: int = EVAL_SEED, bc_weight: float = 0.0, bc_pretrain_steps: int = 0,
          ent_coef: str = "auto", bc_scale: str = "fixed") -> None:
    """One reward mode's run (a child process: one torch thread); ``mode`` may end in
    ``+demos`` (SAC only): the replay buffer then starts with ``demos`` expert episodes, drawn
    at ``demo_share`` of each batch when that is given, imitated by the actor for
    ``bc_pretrain_steps`` before any RL (:func:`behaviour_cloning_pretrain`; the pretrained
    policy is evaluated at step 0 and then acts from the first step: no uniform warm-up), and
    imitated along the way with ``bc_weight`` > 0 (:func:`behaviour_cloning_step`)."""
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(1)
    out.mkdir(parents=True, exist_ok=True)
    curve, ckpt = out / f"{mode}.jsonl", out / f"{mode}_model.zip"
    buffer = out / f"{mode}_replay.pkl"
    reward_mode = mode.removesuffix(DEMOS_SUFFIX)
    env, eval_env = make_env(reward_mode, reward_scale), make_env("sparse")
    cls = SAC if algo == "sac" else PPO
    done_s, t0 = 0.0, time.monotonic()
    if resume and ckpt.exists():
        model = cls.load(ckpt, env=env, device="cpu")
        if algo == "sac" and buffer.exists():
            model.load_replay_buffer(buffer)
        rows = [json.loads(line) for line in curve.read_text().splitlines() if line.strip()]
        done_s = rows[-1]["train_seconds"] if rows else 0.0
    else:
        curve.unlink(missing_ok=True)
        kwargs = ({"learning_starts": 0 if bc_pretrain_steps else 2_000, "batch_size": 256,
                   "ent_coef": ent_coef if ent_coef.startswith("auto") else float(ent_coef)}
                  if algo == "sac" else {"n_steps": 2048})
        if mode.endswith(DEMOS_SUFFIX):
            kwargs |= {"replay_buffer_class": DemoMixReplayBuffer,
                       "replay_buffer_kwargs": {"demo_share": demo_share}}
        model = cls("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **kwargs)
        if mode.endswith(DEMOS_SUFFIX):
            print(f"{mode}: {prefill_with_expert(model, env, demos)} expert transitions in the replay buffer",
                  flush=True)
            model.replay_buffer.mark_demonstrations()
            if bc_pretrain_steps:
                loss = behaviour_cloning_pretrain(model, bc_pretrain_steps)
                rate, subtasks, steps = evaluate(model, eval_env, eval_episodes, eval_seed)
                with open(curve, "a") as f:
                    f.write(json.dumps({"mode": mode, "algo": algo, "seed": seed, "timesteps": 0,
                                        "train_seconds": round(time.monotonic() - t0, 1), "success_rate": rate,
                                        "mean_subtasks": subtasks, "mean_steps": steps,
                                        "bc_pretrain_steps": bc_pretrain_steps, "bc_loss": round(loss, 4)}) + "\n")
                print(f"{mode}: behaviour cloning, {bc_pretrain_steps} steps (loss {loss:.3f}): success {rate:.0%}, "
                      f"sub-tasks {subtasks:.2f}", flush=True)
    env.reset(seed=seed)
    start = t0 - done_s  # the budget counts from before any prefill

    class Checkpoints(BaseCallback):
        def _on_step(self) -> bool:
            if bc_weight and mode.endswith(DEMOS_SUFFIX):
                behaviour_cloning_step(self.model, bc_weight, q_filter=self.num_timesteps > Q_FILTER_AFTER,
                                       q_scaled=bc_scale == "q")
            over = time.monotonic() - start >= seconds  # the budget's end: one last evaluation
            if self.num_timesteps % eval_every == 0 or over:
                elapsed = time.monotonic() - start
                rate, subtasks, steps = evaluate(self.model, eval_env, eval_episodes, eval_seed)
                self.model.save(ckpt)
                if algo == "sac":
                    self.model.save_replay_buffer(buffer)
                with open(curve, "a") as f:
                    f.write(json.dumps({"mode": mode, "algo": algo, "seed": seed, "timesteps": self.num_timesteps,
                                        "train_seconds": round(elapsed, 1), "success_rate": rate,
                                        "mean_subtasks": subtasks, "mean_steps": steps}) + "\n")
                print(f"{mode}: {self.num_timesteps} steps, {elapsed / 60:.1f} min, success {rate:.0%}, "
                      f"sub-tasks {subtasks:.2f}", flush=True)
            return not over

    model.learn(total_timesteps=10**9, callback=Checkpoints(), reset_num_timesteps=not resume)
    env.close()
    eval_env.close()


def plot(out: Path, modes: list[str], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for mode in modes:
        rows = [json.loads(line) for line in (out / f"{mode}.jsonl").read_text().splitlines() if line.strip()]
        ax.plot([r["timesteps"] for r in rows], [100 * r["success_rate"] for r in rows], marker="o", label=mode)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("success rate on evaluation seeds (%)")
    ax.set_ylim(-5, 105)
    ax.set_title(title, fontsize=9)
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def table_row(mode: str, rows: list[dict]) -> str:
    """One mode's row of the BENCHMARKS table: the behaviour-cloned policy's evaluation (the
    step-0 row, when there is one) is kept out of the best-after-learning column."""
    pretrained = [r for r in rows if "bc_pretrain_steps" in r]
    learned = [r for r in rows if "bc_pretrain_steps" not in r] or rows
    last = rows[-1]
    bc = f"{pretrained[0]['success_rate']:.0%} ({pretrained[0]['bc_pretrain_steps']:,} steps)" if pretrained else "-"
    return (f"| {mode} | {last['timesteps']:,} | {len(learned)} | {bc} "
            f"| {max(r['success_rate'] for r in learned):.0%} | {last['success_rate']:.0%} "
            f"| {last['mean_subtasks']:.2f} |")


def _valid_ent_coef(value: str) -> bool:
    """SAC's ``ent_coef`` forms: ``auto``, ``auto_INIT`` or a number, INIT and the number positive."""
    if value == "auto":
        return True
    try:
        return float(value.removeprefix("auto_")) > 0
    except ValueError:
        return False


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algo", choices=("sac", "ppo"), default="sac")
    p.add_argument("--modes", default="sparse,dense",
                   help=f"comma-separated, from {', '.join(MODES)}; a mode ending in {DEMOS_SUFFIX} (SAC only) "
                        "starts its replay buffer with --demos scripted-expert episodes")
    p.add_argument("--demos", type=int, default=20, help="expert episodes for the +demos modes")
    p.add_argument("--demo-share", type=float, default=None,
                   help="fraction of each SAC batch drawn from the demonstrations (RLPD: 0.5); default: "
                        "sampled like the agent's own transitions")
    p.add_argument("--reward-scale", type=float, default=1.0, help="multiplies the training reward")
    p.add_argument("--bc-weight", type=float, default=0.0,
                   help="+demos modes: weight of a behaviour-cloning actor step on the demonstrations after each "
                        "environment step (Nair et al. 2018, with the Q-filter); 0: none")
    p.add_argument("--bc-scale", choices=("fixed", "q"), default="fixed",
                   help="q: --bc-weight is also multiplied by the batch's mean |Q| (TD3+BC's scaling)")
    p.add_argument("--bc-pretrain-steps", type=int, default=0,
                   help="+demos modes: behaviour-cloning steps of the actor on the demonstrations before any RL "
                        "(evaluated at step 0; the policy then acts from the first step)")
    p.add_argument("--ent-coef", default="auto",
                   help="SAC's entropy coefficient: auto, auto_INIT (learned from INIT) or a fixed number")
    p.add_argument("--eval-seed", type=int, default=EVAL_SEED,
                   help=f"first evaluation seed (reported runs: {EVAL_SEED:,}; development runs: their own)")
    p.add_argument("--minutes", type=float, default=30.0, help="wall-clock training budget per mode")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-every", type=int, default=10_000, help="environment steps between evaluations")
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--out", type=Path, default=Path("outputs/rl-rewards"))
    p.add_argument("--resume", action="store_true", help="continue each mode from its last checkpoint")
    p.add_argument("--plot", type=Path, default=None, help="write the learning curves here (PNG)")
    p.add_argument("--write", action="store_true", help="append the table to docs/BENCHMARKS.md")
    args = p.parse_args()
    modes = [m for m in args.modes.split(",") if m]
    if bad := [m for m in modes if m.removesuffix(DEMOS_SUFFIX) not in MODES]:
        p.error(f"unknown reward mode {bad[0]!r}; choose from {', '.join(MODES)} (each optionally with "
                f"{DEMOS_SUFFIX})")
    if args.algo != "sac" and any(m.endswith(DEMOS_SUFFIX) for m in modes):
        p.error(f"{DEMOS_SUFFIX} prefills a replay buffer: --algo sac only")
    if args.demo_share is not None and not 0.0 <= args.demo_share <= 1.0:
        p.error(f"--demo-share must be in [0, 1], got {args.demo_share}")
    if args.bc_weight < 0:
        p.error(f"--bc-weight must be non-negative, got {args.bc_weight}")
    if args.bc_weight and not any(m.endswith(DEMOS_SUFFIX) for m in modes):
        p.error(f"--bc-weight imitates the demonstrations: give a mode ending in {DEMOS_SUFFIX}")
    if args.bc_pretrain_steps < 0:
        p.error(f"--bc-pretrain-steps must be non-negative, got {args.bc_pretrain_steps}")
    if args.bc_pretrain_steps and not any(m.endswith(DEMOS_SUFFIX) for m in modes):
        p.error(f"--bc-pretrain-steps imitates the demonstrations: give a mode ending in {DEMOS_SUFFIX}")
    if not _valid_ent_coef(args.ent_coef):
        p.error(f"--ent-coef must be auto, auto_INIT (INIT > 0) or a positive number, got {args.ent_coef!r}")
    if args.reward_scale <= 0:
        p.error(f"--reward-scale must be positive, got {args.reward_scale}")
    os.environ.setdefault("MUJOCO_GL", "egl")
    ctx = mp.get_context("spawn")
    procs = [ctx.Process(target=train, args=(m, args.algo, 60 * args.minutes, args.seed, args.eval_every,
                                              args.eval_episodes, args.out, args.resume, args.demos,
                                              args.demo_share, args.reward_scale, args.eval_seed,
                                              args.bc_weight, args.bc_pretrain_steps, args.ent_coef,
                                              args.bc_scale))
             for m in modes]
    for proc in procs:
        proc.start()
    for proc in procs:
        proc.join()
    if any(proc.exitcode for proc in procs):
        raise SystemExit(f"a run failed: exit codes {[proc.exitcode for proc in procs]}")
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    title = f"SB3 {args.algo.upper()}, Individual Move, 1 block, state, seed {args.seed}, {args.minutes:g} min each"
    if args.plot:
        plot(args.out, modes, args.plot, title)
    demo_opts = "" if args.demo_share is None else f" --demo-share {args.demo_share:g}"
    demo_opts += f" --bc-weight {args.bc_weight:g} --bc-scale {args.bc_scale}" if args.bc_weight else ""
    demo_opts += f" --bc-pretrain-steps {args.bc_pretrain_steps}" if args.bc_pretrain_steps else ""
    demo_opts += f" --ent-coef {args.ent_coef}" if args.ent_coef != "auto" else ""
    lines = [f"### RL from state with each reward mode ({dt.date.today().isoformat()})", "",
             f"Machine: {platform.machine()}, {os.cpu_count()} cores, no GPU; commit {commit}. Command: "
             f"`python bench/rl_rewards.py --algo {args.algo} --modes {args.modes} --minutes {args.minutes:g} "
             f"--seed {args.seed} --eval-every {args.eval_every} --eval-episodes {args.eval_episodes} "
             f"--demos {args.demos}{demo_opts} --reward-scale {args.reward_scale:g} --eval-seed {args.eval_seed}`: "
             f"{title}; the modes ran side by side, one core each; evaluation on seeds {args.eval_seed:,}+i"
             f"{'' if args.eval_seed == EVAL_SEED else ' (development seeds)'}, deterministic "
             f"actions, episodes of at most {EPISODE_STEPS} steps.", "",
             "| reward mode | environment steps | evaluations | behaviour cloning only (step 0) "
             "| best success rate after | last success rate | last mean sub-tasks (of 2) |",
             "|---|---|---|---|---|---|---|"]
    for mode in modes:
        rows = [json.loads(line) for line in (args.out / f"{mode}.jsonl").read_text().splitlines() if line.strip()]
        lines.append(table_row(mode, rows))
    text = "\n".join(lines) + "\n"
    print(text)
    if args.write:
        from _benchmarks_md import append_to_benchmarks

        append_to_benchmarks(text)


if __name__ == "__main__":
    main()
