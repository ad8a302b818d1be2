"""The episode loop: one agent, one env, one :class:`EpisodeSpec` -> one results row.

The harness, not the agent, reads the step info (the evaluation detector). Per step it
calls the agent (with the observation keys the agent declared, and the current command
for planner-guided agents), checks the action, steps the env, and stops on the first of:
success, or an illegal move under the ``strict`` protocol (env ``terminated``), no
progress for ``no_progress_limit`` steps (env ``truncated``), the protocol's episode cap
(``paper``: 7050 steps) or the optional step or wall-time limit (``time_limit``), or an
exception raised by the agent or an invalid action (``agent_error``, with the message).
:meth:`EnvConfig.for_agent` turns a protocol (:mod:`hanoi_env.benchmark.protocols`)
into the env's ``illegal_move`` and the cap.

The agent's ``reset`` gets the task statement only (:func:`~hanoi_env.benchmark.agents.agent_reset_info`:
``task``, ``prompt``, ``blocks``, ``goal``, ``episode_seed``); privileged agents get the
whole reset info (``initial`` included).

The row's fields are documented in :mod:`hanoi_env.benchmark.results`.
"""

from __future__ import annotations

import json
import logging
import math
import os
import socket
import time
import traceback
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from hanoi_env.benchmark.agents import AgentRef, AgentRequirements, agent_reset_info
from hanoi_env.benchmark.errors import UsageError
from hanoi_env.benchmark.interrupts import raise_if_interrupted
from hanoi_env.benchmark.protocols import DEFAULT_PROTOCOL, Protocol, get_protocol
from hanoi_env.benchmark.settings import EpisodeSpec, Setting
from hanoi_env.benchmark.video import VIDEO_CAMERAS, EpisodeVideo
from hanoi_env.spec import CONTROL_FREQ, check_action, check_camera_size
from hanoi_env.task import Configuration

__all__ = [
    "TERMINATIONS",
    "EnvConfig",
    "EpisodeLimits",
    "EpisodeRunner",
    "WorkerConfig",
    "physics_fingerprint",
    "quiet_robosuite",
    "run_episode",
]

TERMINATIONS = ("success", "illegal_move", "no_progress", "time_limit", "agent_error")


@dataclass(frozen=True)
class EnvConfig:
    """How the harness makes ``HanoiRobosuite-v0`` for one agent and setting."""

    n_blocks: int
    task: str
    obs_mode: str
    cameras: tuple[str, ...]
    camera_size: int = 256
    no_progress_limit: int = 750
    illegal_move: str = "fail"
    max_episode_steps: int | None = None  # the protocol's episode cap of the setting (``time_limit``); None: none
    perturbation: tuple[tuple[str, float], ...] = ()  # the setting's (hanoi_env.perturbations); () none

    @classmethod
    def for_agent(cls, setting: Setting, req: AgentRequirements, camera_size: int = 256,
                  no_progress_limit: int | None = None, protocol: str | Protocol = DEFAULT_PROTOCOL) -> EnvConfig:
        """The env of ``setting`` for an agent under ``protocol``.

        ``no_progress_limit`` None takes the protocol's (750); another value is a recorded deviation.
        """
        p = get_protocol(protocol)
        if no_progress_limit is None:
            no_progress_limit = p.no_progress_limit
        check_camera_size(camera_size, "camera size", UsageError)
        if isinstance(no_progress_limit, bool) or not isinstance(no_progress_limit, int) or no_progress_limit < 1:
            raise UsageError(f"no-progress limit must be a positive integer, got {no_progress_limit!r}")
        return cls(setting.n_blocks, setting.task, req.obs_mode, req.cameras, camera_size, no_progress_limit,
                   p.illegal_move, p.episode_cap(setting.n_blocks), setting.perturbation)

    def make(self, cameras: tuple[str, ...] | None = None):
        import gymnasium as gym

        import hanoi_env  # noqa: F401  (registers the env)

        cameras = self.cameras if cameras is None else cameras
        # a privileged agent's episode filmed: the cameras are rendered beside the block poses
        obs_mode = "rgb+state" if self.obs_mode == "state" and cameras else self.obs_mode
        return gym.make(
            "HanoiRobosuite-v0", n_blocks=self.n_blocks, task=self.task, obs_mode=obs_mode,
            cameras=cameras, camera_size=self.camera_size,
            no_progress_limit=self.no_progress_limit, illegal_move=self.illegal_move,
            perturbation=dict(self.perturbation) or None,
            disable_env_checker=True,
            max_episode_steps=-1,  # the protocol's cap is the runner's (EpisodeLimits), not a TimeLimit
        )

    def to_dict(self) -> dict[str, Any]:
        return {"n_blocks": self.n_blocks, "task": self.task, "obs_mode": self.obs_mode,
                "cameras": list(self.cameras), "camera_size": self.camera_size,
                "no_progress_limit": self.no_progress_limit, "illegal_move": self.illegal_move,
                "max_episode_steps": self.max_episode_steps,
                **({"perturbation": dict(self.perturbation)} if self.perturbation else {})}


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


def _below_error(record: logging.LogRecord) -> bool:
    return record.levelno >= logging.ERROR


def quiet_robosuite() -> None:
    """Show only robosuite's errors (its import and controller set-up warn on every env).

    A filter on robosuite's logger, so it holds even though robosuite resets the level
    when imported. Used by the CLI and the worker processes, not by library imports.
    """
    logger = logging.getLogger("robosuite_logs")
    if _below_error not in logger.filters:
        logger.addFilter(_below_error)


def physics_fingerprint(env, block_ids) -> dict[str, Any]:
    """What the episode starts from (:meth:`hanoi_env.env.HanoiRobosuiteEnv.physics_fingerprint`)."""
    return env.unwrapped.physics_fingerprint(block_ids)


def _check_action(action: Any) -> np.ndarray:
    return check_action(action, "the agent's action")


def _error_text(err: BaseException) -> dict[str, str]:
    tb = "".join(traceback.format_exception(type(err), err, err.__traceback__))
    return {"message": f"{type(err).__name__}: {err}", "traceback": tb[-4000:]}


def run_episode(env, agent, req: AgentRequirements, spec: EpisodeSpec, *, limits: EpisodeLimits = EpisodeLimits(),
                energy=None, video: EpisodeVideo | None = None) -> dict[str, Any]:
    """Play one episode; returns its results row (without ``energy`` when ``energy`` is None).

    ``energy`` is an :class:`~hanoi_env.benchmark.energy.EnergySession`: a window spans
    the agent's reset and every step (env reset excluded).
    """
    obs, info = env.reset(seed=spec.seed, options=spec.reset_options())
    start = physics_fingerprint(env, Configuration.from_mapping(spec.initial).blocks)
    keys = req.observation_keys()
    agent_info = agent_reset_info(info, spec.seed, req.privileged)
    guided = req.planner_guided
    command = spec.first_command() if guided else None
    commands = [command] if guided else None
    subtasks_total = 2 * spec.optimal_moves
    step_info: Mapping[str, Any] = {}
    steps, agent_time = 0, 0.0
    termination: str | None = None
    error: dict[str, str] | None = None
    window = f"episode-{spec.index}"
    if video is not None:
        video.write(obs, command or spec.first_command())
    if energy is not None:
        energy.begin(window)
    t0 = time.perf_counter()
    try:
        try:
            agent.reset({k: obs[k] for k in keys}, agent_info)
        except Exception as err:
            termination, error = "agent_error", _error_text(err)
        max_steps, max_seconds = limits.max_steps, limits.max_seconds
        while termination is None:
            ta = time.perf_counter()
            try:
                view = {k: obs[k] for k in keys}
                action = _check_action(agent.act(view, command) if guided else agent.act(view))
            except Exception as err:
                termination, error = "agent_error", _error_text(err)
                break
            agent_time += time.perf_counter() - ta
            obs, _, terminated, truncated, step_info = env.step(action)
            steps += 1
            raise_if_interrupted()  # a deferred Ctrl-C lands here, between steps
            if guided and step_info["current_command"] != command:
                command = step_info["current_command"]
                commands.append(command)  # type: ignore[union-attr]
            if video is not None:
                video.write(obs, step_info["current_command"])
            if terminated or truncated:
                termination = step_info.get("termination") or ("success" if step_info.get("success") else "no_progress")
            elif (max_steps is not None and steps >= max_steps) or (
                max_seconds is not None and time.perf_counter() - t0 >= max_seconds
            ):
                termination = "time_limit"
    finally:
        wall = time.perf_counter() - t0
        energy_doc = energy.end(window) if energy is not None else None
        if video is not None:
            video.close()
    completed = int(step_info.get("subtasks_completed", 0))
    row: dict[str, Any] = {
        "type": "episode",
        "episode": spec.index,
        "seed": spec.seed,
        "initial": spec.initial,
        "goal": spec.goal,
        "start": start,
        "optimal_moves": spec.optimal_moves,
        "success": bool(step_info.get("success", False)) and termination == "success",
        "subtasks_completed": completed,
        "subtasks_total": subtasks_total,
        "advancement": completed / subtasks_total if subtasks_total else 1.0,
        "termination": termination,
        "violation": step_info.get("violation"),
        "error": error,
        "steps": steps,
        "sim_time_s": steps / CONTROL_FREQ,
        "wall_time_s": round(wall, 4),
        "agent_time_s": round(agent_time, 4),
        "final_state": step_info.get("symbolic_state", spec.initial),
        "video": str(video.path) if video is not None else None,
        "worker": f"{socket.gethostname()}:{os.getpid()}",
        "finished_at": datetime.now(UTC).isoformat(timespec="seconds"),
    }
    if guided:
        row["commands"] = commands
    record = _agent_record(agent)
    if record is not None:
        row["agent_record"] = record
    if energy_doc is not None:
        row["energy"] = energy_doc
    return row


def _agent_record(agent: Any) -> Any:
    """The agent's ``episode_record()`` (plans, replans, ...) if it has one and it is JSON."""
    fn = getattr(agent, "episode_record", None)
    if not callable(fn):
        return None
    try:
        record = fn()
        json.dumps(record)
    except Exception as err:  # a broken record must not lose the episode
        return {"error": f"episode_record() failed: {type(err).__name__}: {err}"}
    return record


@dataclass(frozen=True)
class WorkerConfig:
    """Everything a process needs to run episodes of one agent and setting (picklable)."""

    agent: AgentRef
    env: EnvConfig
    limits: EpisodeLimits = EpisodeLimits()
    video_dir: str | None = None
    video_episodes: frozenset[int] = field(default_factory=frozenset)
    video_prefix: str = "episode"


class EpisodeRunner:
    """Holds one agent and its env(s) in one process; :meth:`run` plays a spec.

    Episodes picked for video get a second env that renders both cameras (the agent
    still sees only the keys it declared). Every row carries ``provenance_sha256``, the
    digest of the agent it built and its record (:mod:`hanoi_env.benchmark.provenance`),
    so the harness can check every worker built the agent the header records.
    """

    def __init__(self, config: WorkerConfig) -> None:
        from hanoi_env.benchmark.provenance import provenance_digest, provenance_of

        self.config = config
        self.requirements = config.agent.requirements()
        self.agent = config.agent.build()
        self.provenance = provenance_of(config.agent, self.agent)
        self.provenance_sha256 = provenance_digest(self.provenance)
        self._envs: dict[bool, Any] = {}

    def _env(self, video: bool):
        if video not in self._envs:
            cams = tuple(dict.fromkeys((*self.config.env.cameras, *VIDEO_CAMERAS))) if video else None
            self._envs[video] = self.config.env.make(cameras=cams)
        return self._envs[video]

    def video_path(self, spec: EpisodeSpec) -> Path | None:
        if self.config.video_dir is None or spec.index not in self.config.video_episodes:
            return None
        return Path(self.config.video_dir) / f"{self.config.video_prefix}{spec.index:03d}.mp4"

    def run(self, spec: EpisodeSpec, energy=None) -> dict[str, Any]:
        path = self.video_path(spec)
        video = EpisodeVideo(path) if path is not None else None
        limits = self.config.limits.capped(self.config.env.max_episode_steps)
        row = run_episode(self._env(video is not None), self.agent, self.requirements, spec,
                          limits=limits, energy=energy, video=video)
        row["provenance_sha256"] = self.provenance_sha256
        row["provenance"] = self.provenance  # for the harness's check; not written
        return row

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
        self._envs.clear()
        close = getattr(self.agent, "close", None)
        if callable(close):
            close()
