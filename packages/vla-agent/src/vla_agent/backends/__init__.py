"""Policy backends behind :class:`vla_agent.agent.VLAAgent`.

A backend answers the openpi-keyed requests of :mod:`vla_agent.adapter` with an action
chunk (H x 7, the env's action space):

- :class:`~vla_agent.backends.lerobot.LeRobotBackend` (``lerobot``): a LeRobot policy
  directory in this process (needs ``vla-agent[lerobot]``);
- :class:`~vla_agent.backends.openpi.OpenpiBackend` (``openpi``): a remote openpi policy
  server through openpi-client (needs ``vla-agent[openpi]``).

Both have ``name``, ``metadata``, ``reset(seed)``, ``infer(request)``,
``last_infer_seconds`` and ``close()``. Nothing heavy is imported here.
"""

from typing import Any, Protocol

import numpy as np

__all__ = ["Backend"]


class Backend(Protocol):
    """What the agent needs from a backend."""

    name: str
    last_infer_seconds: float

    @property
    def metadata(self) -> dict[str, Any]: ...

    def reset(self, seed: int | None = None) -> None: ...

    def infer(self, request: dict[str, Any]) -> np.ndarray: ...

    def close(self) -> None: ...
