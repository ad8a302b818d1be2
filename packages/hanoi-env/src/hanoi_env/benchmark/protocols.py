"""Evaluation protocols: how an episode may end and which blocks it uses (``--protocol``).

| protocol | illegal move | episode cap | no progress | 3-block settings (``move``, ``hanoi3``) |
|---|---|---|---|---|
| ``paper`` (default) | recorded, the episode goes on (env ``illegal_move="allow"``) | 7050 control steps up to 4 blocks; 5-7 blocks in proportion to their optimal moves (``time_limit``) | 750 steps (``no_progress``) | a random 3 of blocks 1-4 per episode, drawn from the episode seed |
| ``strict`` | ends the episode (``illegal_move``) | none | 750 steps (``no_progress``) | blocks 1-3 |

``paper`` is the paper's released runner (trd44 openpi fork, ``examples/robosuite/main.py``):
``horizon`` 7050, ``task_timeout`` 750, illegal moves do not end the episode (it then
fails through the no-progress rule), and its 3-block runner draws 3 of the 4 blocks.
``strict``: a stacking error ends the episode at once (what version-1 results files recorded).
The paper set its cap for 4-block games (15 optimal moves, 470 steps per move); a setting of
more blocks gets the same steps per move of its tower's ``2**n - 1`` (``cap_reference_moves``,
:func:`hanoi_env.registration.scaled_step_cap`): ``hanoi5`` 14,570 steps, ``hanoi6`` 29,610,
``hanoi7`` 59,690, the random starts as their tower. Results of ``hanoi5`` recorded before this
rule (header ``env.max_episode_steps`` 7050) had the 4-block cap; ``--resume`` refuses to mix
them (the header's cap differs).
``hanoi4`` uses blocks 1-4, ``hanoi5`` to ``hanoi7`` blocks 1-5 to 1-7, under both. The draw is
:meth:`Protocol.block_ids` (``random.Random(f"blocks:{seed}")``), so every agent and
process sees the same blocks for the same seed; the episode list
(:func:`hanoi_env.benchmark.settings.episode_specs`) holds them in its configurations.

A results file records its protocol (header ``protocol``); ``--resume`` and reports
refuse to mix protocols (:class:`~hanoi_env.benchmark.errors.ProtocolMismatchError`).
"""  # noqa: E501

from __future__ import annotations

import random
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from hanoi_env.benchmark.errors import UnknownProtocolError, UsageError
from hanoi_env.registration import (
    PAPER_CAP_REFERENCE_MOVES,
    PAPER_MAX_EPISODE_STEPS,
    scaled_step_cap,
)

__all__ = ["DEFAULT_PROTOCOL", "PAPER_BLOCK_POOL", "PROTOCOLS", "Protocol", "describe_protocol", "get_protocol"]

PAPER_BLOCK_POOL = (1, 2, 3, 4)  # the paper's four blocks


@dataclass(frozen=True)
class Protocol:
    """An evaluation protocol (see the module docstring)."""

    name: str
    illegal_move: str  # the env's ``illegal_move``: "allow" (episode goes on) or "fail" (it ends)
    max_episode_steps: int | None  # control steps before ``time_limit``; None: no cap
    no_progress_limit: int  # steps without a sub-task before ``no_progress``
    block_pool: tuple[int, ...] | None  # settings with fewer blocks draw from it per episode; None: blocks 1..n
    # the cap is max_episode_steps up to this many optimal moves of the setting's tower, then in
    # proportion (scaled_step_cap); None: max_episode_steps for every setting
    cap_reference_moves: int | None = None

    def __post_init__(self) -> None:
        if self.illegal_move not in ("allow", "fail"):
            raise UsageError(
                f"protocol {self.name!r}: illegal_move must be 'allow' or 'fail', got {self.illegal_move!r}"
            )
        for field, value in (("max_episode_steps", self.max_episode_steps),
                             ("no_progress_limit", self.no_progress_limit),
                             ("cap_reference_moves", self.cap_reference_moves)):
            if value is None and field in ("max_episode_steps", "cap_reference_moves"):
                continue
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise UsageError(f"protocol {self.name!r}: {field} must be a positive integer, got {value!r}")

    def episode_cap(self, n_blocks: int) -> int | None:
        """The step cap of an ``n_blocks`` setting (None: no cap)."""
        if self.max_episode_steps is None or self.cap_reference_moves is None:
            return self.max_episode_steps
        return scaled_step_cap(n_blocks, self.max_episode_steps, self.cap_reference_moves)

    def block_ids(self, n_blocks: int, seed: int) -> tuple[int, ...]:
        """The blocks of an episode of ``n_blocks`` blocks with reset seed ``seed`` (sorted)."""
        pool = self.block_pool
        if pool is None or n_blocks >= len(pool):
            return tuple(range(1, n_blocks + 1))
        return tuple(sorted(random.Random(f"blocks:{seed}").sample(pool, n_blocks)))

    def describe(self) -> str:
        return describe_protocol(self.to_dict())

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "illegal_move": self.illegal_move, "max_episode_steps": self.max_episode_steps,
                "no_progress_limit": self.no_progress_limit,
                "block_pool": list(self.block_pool) if self.block_pool is not None else None,
                "cap_reference_moves": self.cap_reference_moves}


PROTOCOLS: dict[str, Protocol] = {
    p.name: p
    for p in (
        Protocol("paper", "allow", PAPER_MAX_EPISODE_STEPS, 750, PAPER_BLOCK_POOL, PAPER_CAP_REFERENCE_MOVES),
        Protocol("strict", "fail", None, 750, None),
    )
}
DEFAULT_PROTOCOL = "paper"


def get_protocol(protocol: str | Protocol = DEFAULT_PROTOCOL) -> Protocol:
    """The protocol called ``protocol`` (a :class:`Protocol` is returned as is)."""
    if isinstance(protocol, Protocol):
        return protocol
    try:
        return PROTOCOLS[protocol]
    except (KeyError, TypeError):
        raise UnknownProtocolError(
            f"unknown evaluation protocol {protocol!r}; choose from {', '.join(PROTOCOLS)}"
        ) from None


def describe_protocol(doc: Mapping[str, Any]) -> str:
    """One line for reports, from a recorded protocol (a results header's ``protocol``)."""
    parts = ["illegal moves do not end an episode" if doc.get("illegal_move") == "allow"
             else "an illegal move ends the episode"]
    cap = doc.get("max_episode_steps")
    ref = doc.get("cap_reference_moves")
    if cap and ref:
        parts.append(f"episodes end at {cap} steps (time_limit), scaled by the tower's optimal moves beyond {ref} "
                     f"({scaled_step_cap(5, cap, ref)} for 5 blocks)")
    else:
        parts.append(f"episodes end at {cap} steps (time_limit)" if cap else "no step cap")
    parts.append(f"{doc.get('no_progress_limit')} steps without a sub-task end one (no_progress)")
    pool = doc.get("block_pool")
    if pool:
        parts.append(f"settings with fewer than {len(pool)} blocks use a random subset of blocks "
                     f"{', '.join(map(str, pool))} per episode seed")
    else:
        parts.append("blocks 1..n")
    return f"{doc.get('name')} protocol: " + "; ".join(parts)
