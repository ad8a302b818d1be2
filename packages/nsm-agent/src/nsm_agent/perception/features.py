"""The regressor's input for one block in one frame.

The paper's 13 features (box px, py, w, h, confidence per camera, end-effector xyz) with
what our segmentation gives in place of a confidence (found flag, blob area), plus the
end-effector orientation (the wrist camera's view depends on it) and the block's half size
(so one regressor serves every block), and the agentview column context: how many other
blocks' blobs lie directly below this one in the image and the sum of their half sizes. A
single static camera cannot tell a higher, farther block from a lower, nearer one along its
viewing ray; the blocks seen beneath it say how high it stands. 23 numbers, all from what
an agent sees (the blobs and the task's block sizes).
"""

from __future__ import annotations

import numpy as np

from nsm_agent.perception.segmentation import MISSING, Blob

__all__ = ["FEATURE_NAMES", "block_features", "column_context"]

_CAM = ["found", "cx", "cy", "w", "h", "area"]
FEATURE_NAMES = (
    [f"agentview_{n}" for n in _CAM] + [f"wrist_{n}" for n in _CAM]
    + ["eef_x", "eef_y", "eef_z", "eef_ax", "eef_ay", "eef_az", "gripper_gap", "half_size"]
    + ["below_count", "below_half_sizes", "above_count"]
)


def column_context(agent_blobs: dict[int, Blob | None], half_sizes: dict[int, float]) -> dict[int, list[float]]:
    """Per block id: [blobs directly below in agentview, their half sizes summed, blobs above]."""
    out: dict[int, list[float]] = {}
    for b, blob in agent_blobs.items():
        if blob is None:
            out[b] = [0.0, 0.0, 0.0]
            continue
        below = above = 0
        below_sum = 0.0
        for o, other in agent_blobs.items():
            if o == b or other is None:
                continue
            if abs(other.cx - blob.cx) > 0.5 * max(blob.width, other.width):
                continue
            if other.cy > blob.cy:
                below += 1
                below_sum += half_sizes[o]
            else:
                above += 1
        out[b] = [float(below), below_sum, float(above)]
    return out


def block_features(agent: Blob | None, wrist: Blob | None, state: np.ndarray, half_size: float,
                   size: int = 256, column: list[float] | None = None) -> list[float]:
    """Feature vector of one block (see the module docstring; ``column`` from :func:`column_context`)."""
    f = agent.features(size) if agent is not None else list(MISSING)
    f += wrist.features(size) if wrist is not None else list(MISSING)
    s = np.asarray(state, dtype=np.float64)
    f += [s[0], s[1], s[2], s[3], s[4], s[5], s[6] - s[7], half_size]
    f += list(column) if column is not None else [0.0, 0.0, 0.0]
    return f
