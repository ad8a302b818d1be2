"""The episode loop: one agent, one env, one :class:`EpisodeSpec` -> what happened.

The harness, not the agent, reads the step info (the evaluation detector). Per step it
calls the agent (with the observation keys the agent declared, and the current command
for planner-guided agents), checks the action, steps the env, and stops on the first of:
success, or an illegal move under the ``strict`` protocol (env ``terminated``), no
progress for ``no_progress_limit`` steps (env ``truncated``), the protocol's episode cap
(``paper``: 7050 steps up to 4 blocks) or the optional step or wall-time limit
(``time_limit``), or an exception raised by the agent or an invalid action
(``agent_error``, with the message).

The agent's ``reset`` gets the task statement only (:func:`~hanoi_env.benchmark.agents.agent_reset_info`:
``task``, ``prompt``, ``blocks``, ``goal``, ``episode_seed``); privileged agents get the
whole reset info (``initial`` included).

Hooks watch an episode without changing it (:class:`EpisodeHook`): the video recorder and
the energy window are hooks. :func:`run_episode` plays one episode with them and builds its
results row (:mod:`hanoi_env.benchmark.run.rows`).
"""

from __future__ import annotations

import math
import time
import traceback
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from hanoi_env.benchmark.agents import AgentRequirements, agent_reset_info
from hanoi_env.benchmark.errors import UsageError
from hanoi_env.benchmark.run.interrupts import raise_if_interrupted
from hanoi_env.benchmark.run.rows import episode_row
from hanoi_env.benchmark.run.video import EpisodeVideo
from hanoi_env.benchmark.settings import EpisodeSpec
from hanoi_env.spec import check_action
from hanoi_env.task import Configuration

__all__ = ["EnergyHook", "EpisodeHook", "EpisodeLimits", "EpisodeOutcome", "VideoHook", "play_episode", "run_episode"]


@dataclass(frozen=True)
class EpisodeLimits:
    """Optional limits on top of the env's no-progress rule (``None``: no limit).

    The user's ``--max-steps``/``--max-seconds``; the protocol's cap is
    :attr:`EnvConfig.max_episode_steps`, applied by :class:`EpisodeRunner`.
    """

    max_steps: int | None = None
    max_seconds: float | None = None

    def __post_init__(self) -> None:
        if self.max_steps is not None and (isinstance(self.max_steps, bool) or not isinstance(self.max_steps, int)
                                           or self.max_steps < 1):
            raise UsageError(f"max steps must be a positive integer, got {self.max_steps!r}")
        if self.max_seconds is not None and not (isinstance(self.max_seconds, int | float)
                                                 and math.isfinite(self.max_seconds) and self.max_seconds > 0):
            raise UsageError(f"max seconds must be a positive number, got {self.max_seconds!r}")

    def capped(self, steps: int | None) -> EpisodeLimits:
        """These limits with at most ``steps`` control steps (None: unchanged)."""
        if steps is None or (self.max_steps is not None and self.max_steps <= steps):
            return self
        return EpisodeLimits(steps, self.max_seconds)

    def to_dict(self) -> dict[str, Any]:
        return {"max_steps": self.max_steps, "max_seconds": self.max_seconds}


class EpisodeHook(Protocol):
    """Watches one episode: ``start`` before the agent's reset (after the env's), ``step``
    after every env step, ``end`` once in any case (also after an error)."""

    def start(self, obs: Mapping[str, Any], command: str) -> None: ...

    def step(self, obs: Mapping[str, Any], info: Mapping[str, Any]) -> None: ...

    def end(self) -> None: ...


class VideoHook:
    """Films the episode: each observation with the current command (:class:`EpisodeVideo`)."""

    def __init__(self, video: EpisodeVideo) -> None:
        self.video = video

    def start(self, obs: Mapping[str, Any], command: str) -> None:
        self.video.write(obs, command)

    def step(self, obs: Mapping[str, Any], info: Mapping[str, Any]) -> None:
        self.video.write(obs, info["current_command"])

    def end(self) -> None:
        self.video.close()


class EnergyHook:
    """One energy window over the agent's reset and every step
    (an :class:`~hanoi_env.benchmark.run.energy.EnergySession`); ``doc`` holds its figures."""

    def __init__(self, energy: Any, window: str) -> None:
        self.energy, self.window = energy, window
        self.doc: dict[str, Any] | None = None

    def start(self, obs: Mapping[str, Any], command: str) -> None:
        self.energy.begin(self.window)

    def step(self, obs: Mapping[str, Any], info: Mapping[str, Any]) -> None:
        pass

    def end(self) -> None:
        self.doc = self.energy.end(self.window)


@dataclass
class EpisodeOutcome:
    """What one episode did: the inputs of its results row."""

    start: dict[str, Any]  # the env's physics fingerprint after reset
    step_info: Mapping[str, Any] = field(default_factory=dict)  # the last step's info
    steps: int = 0
    agent_time_s: float = 0.0
    wall_time_s: float = 0.0
    termination: str | None = None
    error: dict[str, str] | None = None
    commands: list[str] | None = None  # planner-guided agents: the commands given, in order


def play_episode(env, agent, req: AgentRequirements, spec: EpisodeSpec, *, limits: EpisodeLimits = EpisodeLimits(),
                 hooks: Sequence[EpisodeHook] = ()) -> EpisodeOutcome:
    """Play one episode; the clock (``wall_time_s``) spans the agent's reset and every step."""
    obs, info = env.reset(seed=spec.seed, options=spec.reset_options())
    out = EpisodeOutcome(start=env.unwrapped.physics_fingerprint(Configuration.from_mapping(spec.initial).blocks))
    keys = req.observation_keys()
    agent_info = agent_reset_info(info, spec.seed, req.privileged)
    guided = req.planner_guided
    command = spec.first_command() if guided else None
    out.commands = [command] if guided else None
    for hook in hooks:
        hook.start(obs, command or spec.first_command())
    t0 = time.perf_counter()
    try:
        try:
            agent.reset({k: obs[k] for k in keys}, agent_info)
        except Exception as err:
            out.termination, out.error = "agent_error", _error_text(err)
        max_steps, max_seconds = limits.max_steps, limits.max_seconds
        while out.termination is None:
            ta = time.perf_counter()
            try:
                view = {k: obs[k] for k in keys}
                action = check_action(agent.act(view, command) if guided else agent.act(view), "the agent's action")
            except Exception as err:
                out.termination, out.error = "agent_error", _error_text(err)
                break
            out.agent_time_s += time.perf_counter() - ta
            obs, _, terminated, truncated, out.step_info = env.step(action)
            out.steps += 1
            raise_if_interrupted()  # a deferred Ctrl-C lands here, between steps
            if guided and out.step_info["current_command"] != command:
                command = out.step_info["current_command"]
                out.commands.append(command)  # type: ignore[union-attr]
            for hook in hooks:
                hook.step(obs, out.step_info)
            if terminated or truncated:
                info = out.step_info
                out.termination = info.get("termination") or ("success" if info.get("success") else "no_progress")
            elif (max_steps is not None and out.steps >= max_steps) or (
                max_seconds is not None and time.perf_counter() - t0 >= max_seconds
            ):
                out.termination = "time_limit"
    finally:
        out.wall_time_s = time.perf_counter() - t0
        for hook in reversed(hooks):  # the energy window closes before the video file
            hook.end()
    return out


def run_episode(env, agent, req: AgentRequirements, spec: EpisodeSpec, *, limits: EpisodeLimits = EpisodeLimits(),
                energy=None, video: EpisodeVideo | None = None) -> dict[str, Any]:
    """Play one episode and return its results row (without ``energy`` when ``energy`` is None).

    ``energy`` is an :class:`~hanoi_env.benchmark.run.energy.EnergySession`: a window spans
    the agent's reset and every step (env reset excluded).
    """
    hooks: list[EpisodeHook] = []
    if video is not None:
        hooks.append(VideoHook(video))
    energy_hook = EnergyHook(energy, f"episode-{spec.index}") if energy is not None else None
    if energy_hook is not None:
        hooks.append(energy_hook)
    outcome = play_episode(env, agent, req, spec, limits=limits, hooks=hooks)
    return episode_row(spec, outcome, agent, video_path=video.path if video is not None else None,
                       energy=energy_hook.doc if energy_hook is not None else None)


def _error_text(err: BaseException) -> dict[str, str]:
    tb = "".join(traceback.format_exception(type(err), err, err.__traceback__))
    return {"message": f"{type(err).__name__}: {err}", "traceback": tb[-4000:]}
