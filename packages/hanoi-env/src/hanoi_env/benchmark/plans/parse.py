"""Read the commands out of a plan's text: the paper's strict reading and a lenient one.

Commands are the paper's three formats (case, surrounding space, a final period and a
list marker such as ``1.``, ``2)``, ``-`` or ``*`` do not matter)::

    Pick the blue block.
    Place the blue block in the right area.
    Place the blue block on the red block.

``strict`` (the paper's reading, the default): every non-blank line must be a command.

``lenient`` also reads what chat models commonly add around the commands:

- code fence lines (```` ``` ```` or ```` ```text ````) and Markdown emphasis
  (``**``, ``__``, backticks) are dropped;
- numbering such as ``Step 1:``, ``**Step 1:**``, ``1.``, ``(1)`` is dropped;
- "onto" and "on top of" read as "on", "into" as "in", "pick up" as "pick", "cube" as
  "block" (the paper's released prompt named the blocks cubes: ``vla-agent plan --prompt
  released-v1``);
- lines before the first command (a preamble) and after the last one (a closing
  sentence) are skipped; a non-command line *between* commands is still unparseable,
  and so is a text with lines but no command at all.

:func:`parse_plan` returns the commands with their 1-based line numbers, or raises
:class:`UnparseablePlanError` naming the first line it cannot read.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

from hanoi_env.task import AREAS, BLOCKS

__all__ = ["PARSE_MODES", "Command", "UnparseablePlanError", "parse_command", "parse_plan"]

PARSE_MODES = ("strict", "lenient")
_COLOURS = {b.colour: b.id for b in BLOCKS.values()}
_COLOUR = "|".join(_COLOURS)
_AREA = "|".join(AREAS)
_MARKER = re.compile(r"^\s*(?:\d+\s*[.):]|[-*•])\s*")
_PICK = re.compile(rf"^pick the ({_COLOUR}) block$")
_PLACE_AREA = re.compile(rf"^place the ({_COLOUR}) block in the ({_AREA}) area$")
_PLACE_BLOCK = re.compile(rf"^place the ({_COLOUR}) block on the ({_COLOUR}) block$")
# lenient reading
_FENCE = re.compile(r"^\s*```")
_EMPHASIS = re.compile(r"\*\*|__|`")
_LENIENT_MARKER = re.compile(r"^\s*(?:(?:step\s*)?\(?\d+\s*[.):\-]?\)?|[-*•+])\s*(?:[:.\-]\s*)?", re.IGNORECASE)
_VARIANTS = ((re.compile(r"\bon top of\b"), "on"), (re.compile(r"\bonto\b"), "on"),
             (re.compile(r"\binto\b"), "in"), (re.compile(r"^pick up\b"), "pick"), (re.compile(r"\bcube\b"), "block"))


@dataclass(frozen=True)
class Command:
    """``kind`` is ``"pick"`` or ``"place"``; ``target`` (of a place) is a block id or an area."""

    kind: str
    block: int
    target: int | str | None = None


class UnparseablePlanError(ValueError):
    """A plan line that is not a command (``line`` is 1-based, None for the whole text)."""

    def __init__(self, message: str, line: int | None) -> None:
        super().__init__(message)
        self.line = line


def _match(text: str) -> Command | None:
    text = re.sub(r"\s+", " ", text.strip().rstrip(".;").strip().lower())
    if m := _PICK.match(text):
        return Command("pick", _COLOURS[m[1]])
    if m := _PLACE_AREA.match(text):
        return Command("place", _COLOURS[m[1]], m[2])
    if m := _PLACE_BLOCK.match(text):
        return Command("place", _COLOURS[m[1]], _COLOURS[m[2]])
    return None


def parse_command(line: str) -> Command | None:
    """The command a plan line states (strict reading), or None when it is not one."""
    return _match(_MARKER.sub("", line))


def _lenient_command(line: str) -> Command | None:
    text = _EMPHASIS.sub("", line)
    text = _LENIENT_MARKER.sub("", text, count=1)
    text = re.sub(r"\s+", " ", text.strip().lower())
    for pattern, repl in _VARIANTS:
        text = pattern.sub(repl, text)
    return _match(text)


def _lines(plan: str | Sequence[str]) -> list[tuple[int, str]]:
    lines = plan.splitlines() if isinstance(plan, str) else [str(x) for x in plan]
    return [(i, ln) for i, ln in enumerate(lines, 1) if ln.strip()]


def parse_plan(plan: str | Sequence[str], mode: str = "strict") -> list[tuple[int, Command]]:
    """The plan's commands with their 1-based line numbers, read in ``mode`` (see the module)."""
    if mode not in PARSE_MODES:
        raise ValueError(f"unknown parse mode {mode!r}; valid modes are {list(PARSE_MODES)}")
    lines = _lines(plan)
    if mode == "strict":
        out = []
        for n, text in lines:
            cmd = parse_command(text)
            if cmd is None:
                raise UnparseablePlanError(f"not a pick or place command: {text.strip()!r}", n)
            out.append((n, cmd))
        return out
    lines = [(n, text) for n, text in lines if not _FENCE.match(text)]
    read = [(n, text, _lenient_command(text)) for n, text in lines]
    found = [i for i, (_, _, cmd) in enumerate(read) if cmd is not None]
    if not found:
        if lines:
            raise UnparseablePlanError(f"no pick or place command in the text (first line {lines[0][1].strip()!r})",
                                       lines[0][0])
        return []
    out = []
    for n, text, cmd in read[found[0]:found[-1] + 1]:
        if cmd is None:
            raise UnparseablePlanError(f"not a pick or place command between commands: {text.strip()!r}", n)
        out.append((n, cmd))
    return out
