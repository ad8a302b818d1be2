"""Env observation -> policy request, policy action chunk -> env actions (conventions: :mod:`vla_agent.conventions`).

A request uses openpi's observation keys (the paper's runner sends exactly these), so the
same dict goes to a remote openpi server, to ``vla-agent serve`` and to the in-process
LeRobot backend:

| key | value |
|---|---|
| ``observation/image`` | the agentview image (uint8 HxWx3) |
| ``observation/wrist_image`` | the wrist image (uint8 HxWx3) |
| ``observation/state`` | the env's ``state`` (float32, 8) |
| ``prompt`` | the end-to-end prompt, or the current sub-task command in the checkpoint's command style |

Both images are oriented by the ``image`` convention and resized with padding to ``image_size``.

A response holds ``actions``: a chunk of shape (H, 7) in the env's action space (policy
normalisation already undone). :class:`ActionChunker` executes ``replan_interval`` of them
before asking again, and starts over when the sub-task command changes (the paper's runner
clears its action plan when a sub-task is done); :func:`to_env_action` applies the gripper
sign and rotation zeroing and checks the result.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping

import numpy as np

from vla_agent.conventions import Conventions, orient_image, restyle_command
from vla_agent.preprocess import resize_with_pad

__all__ = [
    "IMAGE_KEY",
    "PROMPT_KEY",
    "STATE_KEY",
    "WRIST_KEY",
    "ActionChunker",
    "ActionDimensionError",
    "make_request",
    "to_env_action",
]

IMAGE_KEY, WRIST_KEY = "observation/image", "observation/wrist_image"
STATE_KEY, PROMPT_KEY = "observation/state", "prompt"
_ENV_IMAGES = {IMAGE_KEY: "agentview_image", WRIST_KEY: "wrist_image"}


class ActionDimensionError(ValueError):
    """A policy returned actions whose shape does not match the env's 7-d action."""


def make_request(observation: Mapping[str, np.ndarray], conventions: Conventions, command: str | None = None) -> dict:
    """The policy request for one observation (module docstring).

    ``command`` is the current sub-task (planner-guided mode, required there); end-to-end
    mode always sends ``conventions.prompt``.
    """
    missing = [k for k in (*_ENV_IMAGES.values(), "state") if k not in observation]
    if missing:
        raise KeyError(f"observation lacks {missing}; it has {sorted(observation)}")
    if conventions.mode == "pg":
        if command is None:
            raise ValueError("planner-guided mode needs the current sub-task command")
        prompt = restyle_command(command, conventions.command_style)
    else:
        prompt = conventions.prompt
    size = conventions.image_size
    request: dict = {
        key: resize_with_pad(orient_image(np.asarray(observation[src]), conventions.image), size, size)
        for key, src in _ENV_IMAGES.items()
    }
    state = np.asarray(observation["state"], dtype=np.float32)
    if state.shape != (conventions.state_dim,):
        raise ValueError(f"state must have shape ({conventions.state_dim},), got {state.shape}")
    request[STATE_KEY] = state
    request[PROMPT_KEY] = prompt
    return request


def check_chunk(actions: np.ndarray, action_dim: int = 7) -> np.ndarray:
    """``actions`` as a float array of shape (H, action_dim), H >= 1, all finite."""
    chunk = np.asarray(actions, dtype=np.float64)
    if chunk.ndim == 1:
        chunk = chunk[None]
    if chunk.ndim != 2 or chunk.shape[0] < 1 or chunk.shape[1] != action_dim:
        raise ActionDimensionError(
            f"the policy returned actions of shape {tuple(np.shape(actions))}; expected (H, {action_dim}) "
            f"(the env's action: 3 position deltas, 3 rotation deltas, gripper)"
        )
    if not np.all(np.isfinite(chunk)):
        raise ValueError("the policy returned non-finite actions")
    return chunk


def to_env_action(action: np.ndarray, conventions: Conventions) -> np.ndarray:
    """One policy action as the env's 7-d action: gripper sign, rotation zeroing, clipped to [-1, 1]."""
    a = check_chunk(action, conventions.action_dim)
    if a.shape[0] != 1:
        raise ActionDimensionError(f"expected one action, got {a.shape[0]}")
    a = a[0].copy()
    if conventions.gripper == "close_negative":
        a[6] = -a[6]
    if conventions.zero_rotation:
        a[3:6] = 0.0
    return np.clip(a, -1.0, 1.0)


class ActionChunker:
    """Executes ``replan_interval`` actions of each chunk; empty again after that or on a new command."""

    def __init__(self, replan_interval: int, action_dim: int = 7):
        if isinstance(replan_interval, bool) or not isinstance(replan_interval, int) or replan_interval < 1:
            raise ValueError(f"replan_interval must be a positive integer, got {replan_interval!r}")
        self.replan_interval = replan_interval
        self.action_dim = action_dim
        self._queue: deque[np.ndarray] = deque()
        self._command: str | None = None

    def reset(self) -> None:
        self._queue.clear()
        self._command = None

    def needs_chunk(self, command: str | None = None) -> bool:
        """True when the policy must be asked: the queue is empty or the command changed."""
        if command != self._command:
            self._queue.clear()
            self._command = command
        return not self._queue

    def push(self, actions: np.ndarray) -> None:
        """Queue the first ``replan_interval`` actions of a chunk (it must hold that many)."""
        chunk = check_chunk(actions, self.action_dim)
        if chunk.shape[0] < self.replan_interval:
            raise ActionDimensionError(
                f"the policy returned a chunk of {chunk.shape[0]} actions, fewer than replan_interval="
                f"{self.replan_interval}; lower replan_interval to at most {chunk.shape[0]}"
            )
        self._queue.clear()
        self._queue.extend(chunk[: self.replan_interval])

    def pop(self) -> np.ndarray:
        if not self._queue:
            raise RuntimeError("no queued action: ask the policy for a chunk first")
        return self._queue.popleft()

    def __len__(self) -> int:
        return len(self._queue)
