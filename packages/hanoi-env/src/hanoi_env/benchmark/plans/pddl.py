"""Convert a PDDL plan (the NSM planner's output) into the paper's command text.

A PDDL plan is one ground action per line, e.g. ``(move block2 block3 right)``; lines
that are blank or start with ``;`` (Fast Downward's ``; cost = 7 (unit cost)``) are
skipped, and a prefix before the parenthesis (``0:``, ``1.``) is ignored. Objects are
``block<id>`` and the areas ``left``, ``middle``, ``right`` (case does not matter).

A learned domain's action names and argument order are not fixed, so the converter
reads neither: it simulates the plan on the query's initial configuration and takes
each step as the one legal move whose moved block and destination (the block it lands
on, or the empty area) are among the step's arguments and whose other arguments, if
any, are where the block was (the block under it, or the area it left). At most one
legal move fits: two moved blocks could only fit when each is the other's destination,
and only the smaller on the larger is legal; one block's destinations differ from where
it was. Each move becomes ``Pick the X block.`` and ``Place the X block in the Y area.``
or ``... on the Z block.``.

:func:`pddl_to_commands` raises :class:`PddlPlanError` with the 1-based ``line`` of a
step that is not an action (``unparseable``) or fits no legal move (``illegal``).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence

from hanoi_env.task import AREAS, Configuration

__all__ = ["PddlPlanError", "pddl_to_commands"]

_STEP = re.compile(r"^[^(]*\(\s*([^()\s]+)((?:\s+[^()\s]+)*)\s*\)\s*$")
_BLOCK = re.compile(r"^block(\d+)$")


class PddlPlanError(ValueError):
    """A PDDL plan step the converter cannot turn into a move; ``kind`` is unparseable or illegal."""

    def __init__(self, message: str, line: int, kind: str) -> None:
        super().__init__(message)
        self.line = line
        self.kind = kind


def _object(value: int | str) -> str:
    return value if isinstance(value, str) else f"block{value}"


def _step_args(text: str, n: int) -> tuple[str, ...]:
    m = _STEP.match(text.strip())
    if m is None:
        raise PddlPlanError(f"not a PDDL action '(name arg ...)': {text.strip()!r}", n, "unparseable")
    args = tuple(a.lower() for a in m[2].split())
    for a in args:
        if not (_BLOCK.match(a) or a in AREAS):
            raise PddlPlanError(f"unknown object {a!r} in {text.strip()!r}; objects are block<id> and "
                                f"the areas {list(AREAS)}", n, "unparseable")
    return args


def pddl_to_commands(initial: Configuration | Mapping[str, Sequence[int]], plan: str | Sequence[str]) -> str:
    """The command text of a PDDL ``plan`` run from ``initial`` (two lines per move)."""
    config = Configuration.coerce(initial)
    lines = plan.splitlines() if isinstance(plan, str) else [str(x) for x in plan]
    out: list[str] = []
    for n, text in enumerate(lines, 1):
        if not text.strip() or text.strip().startswith(";"):
            continue
        args = set(_step_args(text, n))
        fits = []
        for move in config.legal_moves():
            moved = f"block{move.block}"
            dest = _object(move.onto if move.onto is not None else move.target)
            sources = {_object(config.below(move.block)), move.source}
            if moved in args and dest in args and args <= {moved, dest, *sources}:
                fits.append(move)
        if len(fits) != 1:  # more than one cannot happen (see the module docstring); be explicit
            why = "no legal move" if not fits else f"{len(fits)} legal moves"
            raise PddlPlanError(f"{text.strip()!r} fits {why} in {config}", n, "illegal")
        move = fits[0]
        out += [move.pick_command(), move.place_command()]
        config = config.apply(move)
    return "\n".join(out)
