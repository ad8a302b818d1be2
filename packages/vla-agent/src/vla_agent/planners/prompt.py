"""The planning prompt sent with every query's two images, versioned.

The wording is the paper's: its released planner script
(``planning/vlm/hanoi_vlm_planner.py`` of price-is-not-right/price-is-not-right,
``planning_prompt`` for three of the four cubes, ``four_cube_planning_prompt`` for all four)
explains the scene (coloured cubes as disks, the left/middle/right areas as pegs, the
size order of the colours), the rules, that the first image is the initial state and the
second the goal, the actions, and asks for one action per line.

Two prompts (:data:`PROMPTS`):

- ``hanoi-commands-v1`` (:data:`PROMPT_VERSION`, the default): that wording with the
  actions in this suite's sub-task command formats ("Pick the blue block.", "Place the blue
  block in the right area.", "Place the blue block on the red block."), so that a plan that
  follows the prompt is read by ``hanoi-bench plans`` in its strict mode; "cube" reads
  "block" throughout (the commands name blocks).
- ``released-v1``: the released text verbatim (actions "pick the {color} cube", "place
  the {color} cube on top of the {color} cube", no final period). Answers in that format
  need ``hanoi-bench plans --parse lenient`` (which reads "cube" and "on top of").

The released script has two fixed texts; here the one sentence that differs between
them is generated from the query: the colours named are those of the palette up to
``max(4, the largest block id present)`` (the paper's four, plus purple for 5-block
tasks), and "However, only three of the four cubes are present. You should pay attention
to which three colors are present." appears whenever fewer blocks are present than
colours named. For the paper's query set this reproduces its two texts exactly (with the
``released-v1`` prompt). The prompt name and its text are stored with every answer.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

__all__ = ["DEFAULT_COLOURS", "PROMPTS", "PROMPT_VERSION", "build_prompt"]

PROMPT_VERSION = "hanoi-commands-v1"
DEFAULT_COLOURS = ("blue", "red", "green", "yellow", "purple")  # block ids 1..5, smallest first (FACTS.md)
_NUMBERS = ("zero", "one", "two", "three", "four", "five")

_HEAD = ("You are a helpful robot planner playing towers of hanoi. The colored {things} represent the disks and the "
         "three rectangular areas (the left area, the middle area, the right area) represent the three pegs in towers "
         "of Hanoi. Smaller {things} are marked with smaller numbers and bigger {things} are marked with bigger "
         "numbers. ")
_RULES = ("In towers of Hanoi, you can only pick up {things} from the top of the stacks, and you can only place a "
          "{thing} in either an empty area or on top of a {thing} that is bigger. You should plan a sequence of "
          "actions to achieve the goal shown in the second image from the initial state shown in the first image. "
          "You are able to execute the following actions: \n")
_TAIL = ("Please provide a step-by-step plan where each action step is separated by a newline to achieve the goal. "
         "Let's think step by step. Output your plan in the following example format:\n")

PROMPTS: dict[str, dict[str, str]] = {
    PROMPT_VERSION: {
        "thing": "block", "things": "blocks",
        "actions": ("Pick the {colour} block.\nPlace the {colour} block in the {left|middle|right} area.\n"
                    "Place the {colour} block on the {colour} block.\n"),
        "example": "Pick the blue block.\nPlace the blue block in the right area.\n",
    },
    "released-v1": {
        "thing": "cube", "things": "cubes",
        "actions": ("pick the {color} cube\nplace the {color} cube in the {left|middle|right} area. \n"
                    "place the {color} cube on top of the {color} cube.\n"),
        "example": "pick the blue cube\nplace the blue cube in the right area\n",
    },
}


def _count(n: int) -> str:
    return _NUMBERS[n] if 0 <= n < len(_NUMBERS) else str(n)


def build_prompt(block_ids: Sequence[int], version: str = PROMPT_VERSION,
                 colours: Sequence[str] = DEFAULT_COLOURS) -> str:
    """The prompt of a query whose task has ``block_ids`` (1 = smallest), ``colours`` by id from 1."""
    if version not in PROMPTS:
        raise ValueError(f"unknown prompt {version!r}; valid prompts are {list(PROMPTS)}")
    ids = sorted({int(b) for b in block_ids})
    if not ids or ids[0] < 1 or ids[-1] > len(colours):
        raise ValueError(f"block ids must be 1..{len(colours)} (one per colour), got {list(block_ids)}")
    p = PROMPTS[version]
    named = list(colours[:max(4, ids[-1])])
    order = "".join(
        f"The {a} {p['thing']} is smaller than the {b} {p['thing']}. " for a, b in itertools.pairwise(named)
    )
    present = ""
    if len(ids) < len(named):
        k, m = _count(len(ids)), _count(len(named))
        verb = "is" if len(ids) == 1 else "are"
        present = (f"However, only {k} of the {m} {p['things']} {verb} present. "
                   f"You should pay attention to which {k} colors {verb} present. ")
    return (_HEAD.format(**p) + order + present + _RULES.format(**p) + p["actions"] + _TAIL + p["example"])
