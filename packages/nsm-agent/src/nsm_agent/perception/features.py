"""The regressor's input for one block in one frame.

The paper's 13 features (box px, py, w, h, confidence per camera, end-effector xyz) with
what our segmentation gives in place of a confidence (found flag, blob area), plus the
end-effector orientation (the wrist camera's view depends on it) and the block's half size
(so one regressor serves every block). 20 numbers, all from what an agent sees.
"""

from __future__ import annotations

import numpy as np

from nsm_agent.perception.segmentation import MISSING, Blob

__all__ = ["FEATURE_NAMES", "block_features"]

_CAM = ["found", "cx", "cy", "w", "h", "area"]
FEATURE_NAMES = (
    [f"agentview_{n}" for n in _CAM] + [f"wrist_{n}" for n in _CAM]
    + ["eef_x", "eef_y", "eef_z", "eef_ax", "eef_ay", "eef_az", "gripper_gap", "half_size"]
)


def block_features(agent: Blob | None, wrist: Blob | None, state: np.ndarray, half_size: float,
                   size: int = 256) -> list[float]:
    """Feature vector of one block (see the module docstring)."""
    f = agent.features(size) if agent is not None else list(MISSING)
    f += wrist.features(size) if wrist is not None else list(MISSING)
    s = np.asarray(state, dtype=np.float64)
    f += [s[0], s[1], s[2], s[3], s[4], s[5], s[6] - s[7], half_size]
    return f
