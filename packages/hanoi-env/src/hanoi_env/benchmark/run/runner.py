"""The harness's side of a worker: the env an agent gets, and one agent playing spec after spec.

:meth:`EnvConfig.for_agent` turns a setting and a protocol (:mod:`hanoi_env.benchmark.protocols`)
into the env's arguments (``illegal_move``, the episode cap); :class:`WorkerConfig` is all a
process needs (picklable); :class:`EpisodeRunner` builds the agent once and plays each spec
through :func:`~hanoi_env.benchmark.run.episode.run_episode`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hanoi_env.benchmark.agents import AgentRef, AgentRequirements
from hanoi_env.benchmark.errors import UsageError
from hanoi_env.benchmark.protocols import DEFAULT_PROTOCOL, Protocol, get_protocol
from hanoi_env.benchmark.run.episode import EpisodeLimits, run_episode
from hanoi_env.benchmark.run.video import VIDEO_CAMERAS, EpisodeVideo
from hanoi_env.benchmark.settings import EpisodeSpec, Setting
from hanoi_env.spec import check_camera_size

__all__ = ["TERMINATIONS", "EnvConfig", "EpisodeRunner", "WorkerConfig", "quiet_robosuite"]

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


@dataclass(frozen=True)
class WorkerConfig:
    """Everything a process needs to run episodes of one agent and setting (picklable)."""

    agent: AgentRef
    env: EnvConfig
    limits: EpisodeLimits = field(default_factory=EpisodeLimits)
    video_dir: str | None = None
    video_episodes: frozenset[int] = field(default_factory=frozenset)
    video_prefix: str = "episode"


class EpisodeRunner:
    """Holds one agent and its env(s) in one process; :meth:`run` plays a spec.

    Episodes picked for video get a second env that renders both cameras (the agent
    still sees only the keys it declared). Every row carries ``provenance_sha256``, the
    digest of the agent it built and its record (:mod:`hanoi_env.benchmark.run.provenance`),
    so the harness can check every worker built the agent the header records.
    """

    def __init__(self, config: WorkerConfig) -> None:
        from hanoi_env.benchmark.run.provenance import provenance_digest, provenance_of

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
