"""The env's names and limits, in one place: cameras, control rate, action and ``state`` layout.

Everything in hanoi-env that names a camera, the control rate, an index of ``state`` or of the
action, or a bound on ``camera_size`` takes it from here. Agents in other distributions read
the same facts in ``docs/formats/observation.md`` (they do not import hanoi-env).

``state`` (float32, 8 values):

| index | name | meaning |
|---|---|---|
| 0-2 | ``eef_pos`` | grip site position, world frame, m (robosuite's ``robot0_eef_pos``) |
| 3-5 | ``eef_axis_angle`` | hand orientation, axis-angle, rad (``robot0_eef_quat`` via ``quat2axisangle``) |
| 6 | ``finger_left`` | left finger joint, m (positive when open) |
| 7 | ``finger_right`` | right finger joint, m (negative when open) |

The action (float32, 7 values in [-1, 1]): ``dx, dy, dz, droll, dpitch, dyaw`` (robosuite
OSC_POSE deltas, at most 0.05 m and 0.5 rad per step) and the gripper (-1 open, +1 close).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "ACTION_SIZE",
    "AGENTVIEW",
    "CAMERAS",
    "CAMERA_KEYS",
    "CAMERA_SIZE_RANGE",
    "CONTROL_FREQ",
    "EEF_AXIS_ANGLE",
    "EEF_POS",
    "FINGERS",
    "GRIPPER",
    "GRIPPER_CLOSE",
    "GRIPPER_OPEN",
    "STATE_SIZE",
    "WRIST",
    "check_action",
    "check_camera_size",
    "finger_aperture",
]

#: observation key -> MuJoCo camera name, in observation order
CAMERAS: dict[str, str] = {"agentview_image": "agentview", "wrist_image": "robot0_eye_in_hand"}
CAMERA_KEYS: tuple[str, ...] = tuple(CAMERAS)
AGENTVIEW, WRIST = CAMERA_KEYS
CAMERA_SIZE_RANGE = (16, 2048)  # pixels, square images

CONTROL_FREQ = 20  # Hz: one env step is 1/20 s of simulated time

STATE_SIZE = 8
EEF_POS, EEF_AXIS_ANGLE, FINGERS = slice(0, 3), slice(3, 6), slice(6, 8)

ACTION_SIZE = 7
GRIPPER = 6  # the action's gripper index
GRIPPER_OPEN, GRIPPER_CLOSE = -1.0, 1.0


def finger_aperture(state: np.ndarray) -> float:
    """The fingers' opening in metres (left joint minus right joint)."""
    return float(state[6] - state[7])


def check_camera_size(value: Any, name: str = "camera_size", error: type[Exception] = ValueError) -> int:
    """``value`` as an int in :data:`CAMERA_SIZE_RANGE`, else ``error`` naming ``name``."""
    lo, hi = CAMERA_SIZE_RANGE
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or not lo <= value <= hi:
        raise error(f"{name}={value!r} must be an integer from {lo} to {hi}")
    return int(value)


def check_action(action: Any, source: str = "action") -> np.ndarray:
    """``action`` as float64 (7,), else ``ValueError`` (wrong shape, NaN or inf); not clipped."""
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (ACTION_SIZE,):
        raise ValueError(f"{source} must have shape ({ACTION_SIZE},), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{source} contains NaN or inf: {a.tolist()}")
    return a
