"""The one place that defines how environment data meets a VLA policy, and what a checkpoint records.

A policy only works when it is fed data the way it was trained. These are the choices that
differ between the paper's runner (trd44/openpi ``examples/robosuite/main.py``) and this
project's environment, each a field of :class:`Conventions`:

| field | values | meaning |
|---|---|---|
| ``mode`` | ``e2e``, ``pg`` | end-to-end (one constant ``prompt``) or planner-guided (one sub-task command at a time) |
| ``image`` | ``upright``, ``openpi`` | how the images are oriented (below) |
| ``command_style`` | ``paper``, ``released`` | how a sub-task command is worded (below) |
| ``image_size`` | int | square side the client resizes both images to, with padding (224, as pi0) |
| ``replan_interval`` | int | actions executed from each chunk before the policy is asked again (50, the paper's) |
| ``zero_rotation`` | bool | zero every action's three rotation components before ``env.step`` (as the paper's runner) |
| ``gripper`` | ``close_positive``, ``close_negative`` | the sign of the policy's gripper action that closes (env: +1) |
| ``prompt`` | str | the end-to-end prompt (the env's reset info ``prompt``) |
| ``action_dim``, ``state_dim`` | int | 7 and 8: the env's action and ``state`` |
| ``command_input`` | ``text``, ``vector`` | how a ``pg`` policy reads its command (below) |

``image``: ``upright`` is the env's images as they are; ``openpi`` mirrors them left-right,
which is the raw OpenGL frame flipped on both axes (``raw[::-1, ::-1]``), the LIBERO/openpi
convention the paper's runner fed its pi0 (our upright image is ``raw[::-1]``).

``command_style``: ``paper`` is "Place the X block on the Y block." (the paper's text, the
env's commands); ``released`` is "... on top of the Y block." (the paper's released dataset).

``command_input``: ``text`` for a VLA; ``vector`` (the vector of :mod:`vla_agent.command_input`)
for ACT and Diffusion, which have no language input.

:func:`Conventions.save` writes them as ``vla_conventions.json`` next to the checkpoint's own
files; ``vla-agent finetune`` records those of its training data, and every backend checks
a request against them (:meth:`Conventions.check_request`).
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "COMMAND_INPUTS",
    "COMMAND_STYLES",
    "CONVENTIONS_FILE",
    "E2E_PROMPT",
    "GRIPPER_CONVENTIONS",
    "IMAGE_CONVENTIONS",
    "MODES",
    "ConventionError",
    "Conventions",
    "infer_gripper_convention",
    "orient_image",
    "restyle_command",
]

IMAGE_CONVENTIONS = ("upright", "openpi")
COMMAND_STYLES = ("paper", "released")
MODES = ("e2e", "pg")
COMMAND_INPUTS = ("text", "vector")
GRIPPER_CONVENTIONS = ("close_positive", "close_negative")
E2E_PROMPT = "Play Towers of Hanoi"  # the env's reset info "prompt"
CONVENTIONS_FILE = "vla_conventions.json"
FORMAT_VERSION = 1


class ConventionError(ValueError):
    """A convention value is unknown, or a request contradicts what a checkpoint was trained with."""


def _choice(name: str, value: Any, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ConventionError(f"{name} must be one of {list(allowed)}, got {value!r}")


def _positive_int(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConventionError(f"{name} must be a positive integer, got {value!r}")


@dataclass(frozen=True)
class Conventions:
    """How observations become policy inputs and policy outputs become env actions (module docstring)."""

    mode: str = "e2e"
    image: str = "upright"
    command_style: str = "paper"
    image_size: int = 224
    replan_interval: int = 50
    zero_rotation: bool = True
    gripper: str = "close_positive"
    prompt: str = E2E_PROMPT
    action_dim: int = 7
    state_dim: int = 8
    command_input: str = "text"

    def __post_init__(self) -> None:
        _choice("mode", self.mode, MODES)
        _choice("command_input", self.command_input, COMMAND_INPUTS)
        _choice("image", self.image, IMAGE_CONVENTIONS)
        _choice("command_style", self.command_style, COMMAND_STYLES)
        _choice("gripper", self.gripper, GRIPPER_CONVENTIONS)
        for name in ("image_size", "replan_interval", "action_dim", "state_dim"):
            _positive_int(name, getattr(self, name))
        if not isinstance(self.zero_rotation, bool):
            raise ConventionError(f"zero_rotation must be true or false, got {self.zero_rotation!r}")
        if not isinstance(self.prompt, str) or not self.prompt.strip():
            raise ConventionError(f"prompt must be a non-empty string, got {self.prompt!r}")
        if self.action_dim != 7:
            raise ConventionError(f"action_dim must be 7 (the env's OSC_POSE + gripper action), got {self.action_dim}")

    # -- files ------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {"format": FORMAT_VERSION, **asdict(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Conventions:
        data = dict(data)
        version = data.pop("format", FORMAT_VERSION)
        if version != FORMAT_VERSION:
            raise ConventionError(
                f"conventions format {version!r} is not supported (this vla-agent reads {FORMAT_VERSION})"
            )
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConventionError(f"unknown convention field(s) {unknown}; valid fields are {sorted(known)}")
        return cls(**data)

    def save(self, directory: str | Path) -> Path:
        path = Path(directory) / CONVENTIONS_FILE
        path.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        return path

    @classmethod
    def load(cls, directory: str | Path) -> Conventions:
        path = Path(directory) / CONVENTIONS_FILE
        if not path.is_file():
            raise ConventionError(
                f"{path} is missing: the checkpoint does not say which conventions it was trained with "
                "(`vla-agent finetune` writes it; for another checkpoint write it with `vla-agent annotate`)"
            )
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise ConventionError(f"{path} is not valid JSON: {err}") from err
        if not isinstance(data, dict):
            raise ConventionError(f"{path} must hold a JSON object, got {type(data).__name__}")
        return cls.from_dict(data)

    # -- run-time requests ------------------------------------------------------------------
    def check_request(self, **requested: Any) -> Conventions:
        """These conventions with run-time overrides; trained-in choices must match.

        ``image``, ``command_style`` and ``mode`` are properties of the training data: a request
        for another value is an error (feeding mirrored images to an upright-trained policy
        fails silently otherwise). ``replan_interval`` and ``zero_rotation`` are execution
        choices and may be overridden. ``None`` values mean "as trained".
        """
        trained = {"image": "image convention", "command_style": "command style", "mode": "mode"}
        overrides: dict[str, Any] = {}
        for key, value in requested.items():
            if value is None:
                continue
            if key in trained:
                if value != getattr(self, key):
                    raise ConventionError(
                        f"the checkpoint was trained with {trained[key]} {getattr(self, key)!r}, "
                        f"but {value!r} was requested; use a checkpoint trained that way"
                        f" or request {getattr(self, key)!r}"
                    )
            elif key in ("replan_interval", "zero_rotation"):
                overrides[key] = value
            else:
                valid = sorted([*trained, "replan_interval", "zero_rotation"])
                raise ConventionError(f"{key!r} cannot be requested at run time; valid: {valid}")
        return replace(self, **overrides)


def orient_image(image: np.ndarray, convention: str) -> np.ndarray:
    """The env's upright image as a policy trained with ``convention`` expects it.

    ``openpi`` mirrors it left-right: ``upright[:, ::-1] == raw[::-1, ::-1]``, the frame the
    paper's runner sent (the env's upright image is the raw OpenGL frame ``raw[::-1]``).
    """
    _choice("image convention", convention, IMAGE_CONVENTIONS)
    image = np.asarray(image)
    if image.ndim != 3:
        raise ValueError(f"expected an HxWxC image, got shape {image.shape}")
    return image if convention == "upright" else np.ascontiguousarray(image[:, ::-1])


_PLACE_ON = re.compile(r"^Place the (\w+) block on (?:top of )?the (\w+) block\.$")


def restyle_command(command: str, style: str) -> str:
    """A sub-task command in ``style`` (either style in): only block-on-block places differ."""
    _choice("command style", style, COMMAND_STYLES)
    if not isinstance(command, str) or not command.strip():
        raise ValueError(f"a command must be a non-empty string, got {command!r}")
    m = _PLACE_ON.match(command.strip())
    if m is None:
        return command
    on = "on top of the" if style == "released" else "on the"
    return f"Place the {m.group(1)} block {on} {m.group(2)} block."


def infer_gripper_convention(actions: np.ndarray, states: np.ndarray, min_frames: int = 10) -> str:
    """Which gripper action sign closes the fingers in a dataset (``GRIPPER_CONVENTIONS``).

    Compares the finger opening ``state[6] - state[7]`` (Panda finger joints: left positive,
    right negative when open) on frames commanded to close versus open; the closing sign is
    the one under which the fingers are, on average, nearer together. Raises
    :class:`ConventionError` when the data cannot tell (too few frames of either sign, or
    equal openings).
    """
    actions, states = np.asarray(actions, float), np.asarray(states, float)
    if (
        actions.ndim != 2 or actions.shape[1] < 7 or states.ndim != 2 or states.shape[1] < 8
        or len(actions) != len(states)
    ):
        raise ConventionError(f"need N x 7 actions and N x 8 states, got {actions.shape} and {states.shape}")
    opening = states[:, 6] - states[:, 7]
    pos, neg = actions[:, 6] > 0, actions[:, 6] < 0
    if pos.sum() < min_frames or neg.sum() < min_frames:
        raise ConventionError(
            f"cannot tell the gripper convention: {int(pos.sum())} frames with a positive and "
            f"{int(neg.sum())} with a negative gripper action (need {min_frames} of each)"
        )
    closed_when_pos, closed_when_neg = opening[pos].mean(), opening[neg].mean()
    if np.isclose(closed_when_pos, closed_when_neg):
        raise ConventionError("cannot tell the gripper convention: the fingers open equally under both signs")
    return "close_positive" if closed_when_pos < closed_when_neg else "close_negative"
