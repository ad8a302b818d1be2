"""What can go wrong in an episode: sub-step failures the agent recovers from, and the errors
that end the episode."""

from __future__ import annotations

import enum
from dataclasses import dataclass

__all__ = ["AgentFailure", "Failure", "FailureKind", "PerceptionError"]


class AgentFailure(RuntimeError):
    """The episode cannot go on (its message is the reason the harness records)."""


class PerceptionError(AgentFailure):
    """A block of the task that neither camera shows."""


class FailureKind(enum.Enum):
    """Why a sub-step failed."""

    EMPTY_GRASP = "empty-grasp"  # the fingers closed well past the moved block's width
    NOT_HELD = "not-held"  # the grasp ended without the block in the fingers
    TIMEOUT = "timeout"  # the sub-step ran past its timeout
    EXTERNAL = "external"  # raised from outside the agent's own checks (a caller, a test)

    @property
    def missed_grasp(self) -> bool:
        """Whether the fingers closed on less than the block: the grasp aimed where it is not."""
        return self in (FailureKind.EMPTY_GRASP, FailureKind.NOT_HELD)


@dataclass(frozen=True)
class Failure:
    """A failed sub-step: its kind and the reason recorded in the episode's events."""

    kind: FailureKind
    reason: str

    def __str__(self) -> str:
        return self.reason
