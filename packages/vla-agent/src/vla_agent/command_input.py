"""A sub-task command as a vector: how a policy that reads no language follows the planner.

ACT and Diffusion Policy take images, the proprioceptive state and, optionally, one more
vector, ``observation.environment_state``; they have no text input. A planner-guided
(``pg``) ACT or Diffusion policy reads the current sub-task command through that vector
instead: :func:`command_vector` parses the command (either command style) into the
one-hot layout :data:`COMMAND_VECTOR_NAMES`, the same function for the training data
(``vla-agent finetune`` adds the column to its dataset view) and at run time (the
``lerobot`` backend), so the policy sees at inference what training showed it.

| indices | meaning |
|---|---|
| 0, 1 | ``pick``, ``place`` |
| 2-6 | the block the command moves: ``blue``, ``red``, ``green``, ``yellow``, ``purple`` (blocks 1-5) |
| 7-9 | a place into an empty area: ``left``, ``middle``, ``right`` (zeros otherwise) |
| 10-14 | a place onto a block: its colour, as 2-6 (zeros otherwise) |

The E2E prompt ("Play Towers of Hanoi") is not a command: such a policy is ``e2e`` and
reads no vector. Written here because a command is 3-4 words from a closed vocabulary; a
text encoder would have to learn from 20 distinct strings what this parser states.
"""

from __future__ import annotations

import re

import numpy as np

__all__ = ["AREAS", "BLOCK_COLOURS", "COMMAND_FEATURE", "COMMAND_VECTOR_NAMES", "CommandError", "command_vector"]

COMMAND_FEATURE = "observation.environment_state"  # LeRobot's name for a policy's extra state vector
BLOCK_COLOURS = ("blue", "red", "green", "yellow", "purple")  # blocks 1-5 (hanoi-env's catalogue)
AREAS = ("left", "middle", "right")
COMMAND_VECTOR_NAMES = ("pick", "place", *(f"block={c}" for c in BLOCK_COLOURS),
                        *(f"onto_area={a}" for a in AREAS), *(f"onto_block={c}" for c in BLOCK_COLOURS))

_PICK = re.compile(r"^Pick the (\w+) block\.$")
_PLACE_AREA = re.compile(r"^Place the (\w+) block in the (\w+) area\.$")
_PLACE_ON = re.compile(r"^Place the (\w+) block on (?:top of )?the (\w+) block\.$")
_FORMS = ('"Pick the X block."', '"Place the X block in the Z area."', '"Place the X block on (top of) the Y block."')


class CommandError(ValueError):
    """A string that is not a sub-task command of the benchmark (the message names the valid forms)."""


def _index(word: str, names: tuple[str, ...], what: str, command: str) -> int:
    if word not in names:
        raise CommandError(f"{command!r}: unknown {what} {word!r}; valid: {list(names)}")
    return names.index(word)


def command_vector(command: str) -> np.ndarray:
    """``command`` as the float32 vector of :data:`COMMAND_VECTOR_NAMES` (module docstring)."""
    if not isinstance(command, str):
        raise CommandError(f"a command must be a string, got {type(command).__name__}")
    text = command.strip()
    vec = np.zeros(len(COMMAND_VECTOR_NAMES), np.float32)
    n = len(BLOCK_COLOURS)
    if m := _PICK.match(text):
        vec[0] = 1.0
        vec[2 + _index(m.group(1), BLOCK_COLOURS, "block colour", command)] = 1.0
    elif m := _PLACE_AREA.match(text):
        vec[1] = 1.0
        vec[2 + _index(m.group(1), BLOCK_COLOURS, "block colour", command)] = 1.0
        vec[2 + n + _index(m.group(2), AREAS, "area", command)] = 1.0
    elif m := _PLACE_ON.match(text):
        vec[1] = 1.0
        vec[2 + _index(m.group(1), BLOCK_COLOURS, "block colour", command)] = 1.0
        vec[2 + n + len(AREAS) + _index(m.group(2), BLOCK_COLOURS, "block colour", command)] = 1.0
    else:
        raise CommandError(f"{command!r} is not a sub-task command; valid forms: {', '.join(_FORMS)}")
    return vec
