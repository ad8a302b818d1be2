"""The VLA agents of the harness: ``vla-e2e`` (end-to-end) and ``vla-pg`` (planner-guided).

One :class:`VLAAgent` over two backends (:mod:`vla_agent.backends`): ``lerobot`` runs a
policy directory in this process (``policy=DIR``), ``openpi`` asks a remote openpi policy
server (``server=HOST:PORT``: openpi's own, or ``vla-agent serve``). Each control step it
executes the next action of the current chunk; when ``replan_interval`` actions are done,
or the sub-task command changes, it sends a new request (:mod:`vla_agent.adapter`).

Planner-guided mode takes its sub-task commands from the harness (``planner_guided =
True``: ``act(observation, command)``): the harness plans optimally over the reset info's
``initial``/``goal`` and hands over the next command only once its evaluation detector has
seen the current one done, which is the paper's PG-VLA. An agent-side plan could not know
when a sub-task is done without that detector, so vla-pg does not plan itself.

Options (``hanoi-bench run --agent vla-e2e --agent-opt KEY=VALUE``): ``policy`` (default
``$VLA_AGENT_POLICY``), ``server`` (default ``$VLA_AGENT_SERVER``; used when set), ``device``
(``cpu``, ``cuda``), ``image`` / ``command_style`` (the conventions you expect; an error if
the checkpoint was trained otherwise; for an openpi server that does not declare them,
default the paper's checkpoint: ``openpi`` images, ``released`` commands),
``replan_interval`` (at most the policy's action chunk: checked when the agent is built),
``zero_rotation``, ``timeout``, ``retries``, ``seed``, ``threads`` (torch's CPU threads for
an in-process policy, default 1: batch-1 inference with torch's default threads was 30x
slower on a shared 2-core machine), ``warmup`` (default true: one inference on a blank
observation when the agent is built, so the first episode's duration and energy do not
include the policy's cold start; its seconds are in the first episode's record as
``warmup_seconds``). An unknown option is refused with the list of valid ones.

Provenance (what ``hanoi-bench`` writes into results headers): ``model_digest``, the
:func:`~vla_agent.checkpoint.policy_digest` of an in-process policy directory (None for a
server, whose weights this process cannot see), and ``agent_config``, the effective
conventions plus ``device``, ``threads``, ``seed`` and whether a server ran the policy.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from vla_agent.adapter import ActionChunker, make_request, to_env_action
from vla_agent.checkpoint import policy_digest
from vla_agent.conventions import ConventionError, Conventions

__all__ = ["FrameSizeWarning", "VLAAgent", "VLAEndToEnd", "VLAPlannerGuided"]

POLICY_ENV, SERVER_ENV = "VLA_AGENT_POLICY", "VLA_AGENT_SERVER"
# What the paper's pi0 checkpoint was trained with (its released dataset, openpi's runner).
PAPER_REMOTE = {"image": "openpi", "command_style": "released"}


def _resolve(policy: str | None, server: str | None) -> tuple[str | None, str | None]:
    return (policy or os.environ.get(POLICY_ENV) or None, server or os.environ.get(SERVER_ENV) or None)


class FrameSizeWarning(UserWarning):
    """The env's camera frames are not the size the policy was trained on."""


class VLAAgent:
    """A VLA policy playing the Hanoi env (module docstring). Use :class:`VLAEndToEnd` / :class:`VLAPlannerGuided`."""

    cameras: tuple[str, ...] = ("agentview_image", "wrist_image")
    privileged = False
    planner_guided = False
    mode = "e2e"
    label = "vla-e2e"
    model_digest: str | None = None  # an in-process policy's directory digest (module docstring)

    def __init__(self, policy: str | None = None, server: str | None = None, device: str = "cpu",
                 image: str | None = None, command_style: str | None = None, replan_interval: int | None = None,
                 zero_rotation: bool | None = None, timeout: float = 10.0, retries: int = 3, seed: int = 0,
                 threads: int = 1, warmup: bool = True):
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"{self.label}: seed must be an integer >= 0, got {seed!r}")
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ValueError(f"{self.label}: threads must be an integer >= 1, got {threads!r}")
        policy, server = _resolve(policy, server)
        if server is not None:
            from vla_agent.backends.openpi import OpenpiBackend

            self.backend: Any = OpenpiBackend(server, timeout_s=float(timeout), retries=int(retries))
            declared = self.backend.server_metadata.get("vla_conventions")
            if declared is not None:
                trained = Conventions.from_dict(declared)
            else:
                trained = Conventions(mode=self.mode, image=image or PAPER_REMOTE["image"],
                                      command_style=command_style or PAPER_REMOTE["command_style"])
        elif policy is not None:
            import torch

            from vla_agent.backends.lerobot import LeRobotBackend

            if device == "cpu":
                torch.set_num_threads(threads)
            self.backend = LeRobotBackend(policy, device=device)
            trained = self.backend.conventions
            self.model_digest = policy_digest(policy)
        else:
            raise ValueError(f"{self.label}: {self.availability()}")
        try:
            self.conventions = trained.check_request(mode=self.mode, image=image, command_style=command_style,
                                                     replan_interval=replan_interval, zero_rotation=zero_rotation)
            chunk = _chunk_size(self.backend)
            if chunk is not None and self.conventions.replan_interval > chunk:
                raise ConventionError(
                    f"{self.label}: replan_interval {self.conventions.replan_interval} is longer than the policy's "
                    f"action chunk ({chunk} actions); pass --agent-opt replan_interval=N with N <= {chunk}")
        except ConventionError:
            self.backend.close()
            raise
        self.chunker = ActionChunker(self.conventions.replan_interval)
        self.seed = seed
        self.agent_config = {**self.conventions.to_dict(), "device": device, "threads": threads, "seed": seed,
                             "served": server is not None}
        self._record: dict[str, Any] = {}
        self._size_warned = False
        self._warmup_seconds = self._warm_up() if warmup else None

    @classmethod
    def availability(cls, policy: str | None = None, server: str | None = None) -> str | None:
        """None when a checkpoint or a server is given and usable, else what is missing."""
        policy, server = _resolve(policy, server)
        if server is not None:
            try:
                import openpi_client  # noqa: F401
                import websockets  # noqa: F401
            except ImportError as err:
                return f"the openpi backend needs openpi-client: pip install 'vla-agent[openpi]' ({err})"
            from vla_agent.backends.openpi import parse_address, probe

            try:
                host, port = parse_address(server)
            except ValueError as err:
                return str(err)
            reason = probe(host, port, 2.0)
            if reason is None:
                return None
            return f"no policy server at {host}:{port} ({reason}); start one with `vla-agent serve`"
        if policy is None:
            return ("no checkpoint and no server: pass --agent-opt policy=DIR"
                    " (a `vla-agent finetune` output's policy/) "
                    f"or --agent-opt server=HOST:PORT (or set ${POLICY_ENV} / ${SERVER_ENV})")
        from vla_agent.checkpoint import CheckpointError, inspect_checkpoint

        try:
            info = inspect_checkpoint(policy)
        except CheckpointError as err:
            return str(err)
        if info.conventions.mode != cls.mode:
            other = "vla-e2e" if info.conventions.mode == "e2e" else "vla-pg"
            return (f"{policy} was trained {info.conventions.mode} (vla_conventions.json), not {cls.mode}: "
                    f"run it as {other}")
        try:
            import lerobot  # noqa: F401
            import torch  # noqa: F401
        except ImportError as err:
            return f"the in-process backend needs LeRobot: pip install 'vla-agent[lerobot]' ({err})"
        return None

    def _warm_up(self) -> float:
        """One inference on a blank observation (the cold start: lazy init, kernel selection)."""
        import time

        size = (256, 256, 3)
        blank = {"agentview_image": np.zeros(size, np.uint8), "wrist_image": np.zeros(size, np.uint8),
                 "state": np.zeros(self.conventions.state_dim, np.float32)}
        t0 = time.perf_counter()
        self.backend.reset(seed=0)
        self.backend.infer(make_request(blank, self.conventions, "Pick the blue block." if self.mode == "pg" else None))
        return time.perf_counter() - t0

    def reset(self, observation: Mapping[str, np.ndarray], info: Mapping[str, Any]) -> None:
        self.chunker.reset()
        episode_seed = int(info.get("episode_seed", 0))
        self.backend.reset(seed=self.seed * 1_000_003 + episode_seed)
        self._record = {"backend": self.backend.name, "conventions": self.conventions.to_dict(),
                        "inferences": 0, "infer_seconds": 0.0, "prompts": []}
        if self._warmup_seconds is not None:  # the first episode after the build says what warm-up took
            self._record["warmup_seconds"] = round(self._warmup_seconds, 4)
            self._warmup_seconds = None

    def episode_record(self) -> dict[str, Any]:
        """Backend, conventions, number and total seconds of policy requests, prompts sent (in order, deduplicated)."""
        return self._record

    def act(self, observation: Mapping[str, np.ndarray], command: str | None = None) -> np.ndarray:
        if self.conventions.mode == "pg" and command is None:
            raise ValueError(f"{self.label} is planner-guided: act(observation, command) needs the sub-task command")
        key = command if self.conventions.mode == "pg" else None
        if self.chunker.needs_chunk(key):
            if self._record.get("inferences") == 0:
                self._check_frame_size(observation)
            request = make_request(observation, self.conventions, command)
            self.chunker.push(self.backend.infer(request))
            self._record["inferences"] += 1
            self._record["infer_seconds"] += float(self.backend.last_infer_seconds)
            prompts = self._record["prompts"]
            if not prompts or prompts[-1] != request["prompt"]:
                prompts.append(request["prompt"])
        return to_env_action(self.chunker.pop(), self.conventions)

    def _check_frame_size(self, observation: Mapping[str, np.ndarray]) -> None:
        """Warn (once per agent) when the env's frames are not the size an in-process policy
        was trained on: they are resized, which training never showed it."""
        if self._size_warned or self.backend.name != "lerobot":
            return
        shape = np.shape(observation.get("agentview_image"))[:2]
        size = self.conventions.image_size
        if shape and tuple(shape) != (size, size):
            import warnings

            self._size_warned = True
            warnings.warn(FrameSizeWarning(
                f"the policy was trained on {size}x{size} frames but the env renders {shape[1]}x{shape[0]}: "
                f"they are resized, which training never showed it; run it on the env's own {size}x{size} "
                f"renders (hanoi-bench run --camera-size {size})"), stacklevel=3)

    def close(self) -> None:
        self.backend.close()


def _chunk_size(backend: Any) -> int | None:
    """Actions per chunk the policy returns, when its backend says."""
    meta = getattr(backend, "server_metadata", None)
    if meta is None:
        meta = backend.metadata
    value = meta.get("chunk_size")
    return int(value) if isinstance(value, int) and not isinstance(value, bool) and value > 0 else None


class VLAEndToEnd(VLAAgent):
    """``vla-e2e``: the constant prompt every step (the paper's E2E-VLA)."""

    mode = "e2e"
    planner_guided = False
    label = "vla-e2e"


class VLAPlannerGuided(VLAAgent):
    """``vla-pg``: one sub-task command at a time from the harness's optimal plan (the paper's PG-VLA)."""

    mode = "pg"
    planner_guided = True
    label = "vla-pg"

    def act(self, observation: Mapping[str, np.ndarray], command: str | None = None) -> np.ndarray:
        return super().act(observation, command)
