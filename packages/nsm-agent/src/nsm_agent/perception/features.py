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
    """Per block id: [blocks beneath it in agentview, their half sizes summed, blocks above it].

    Stacks are followed link by link (the nearest blob below whose centre lies within half a
    blob width), so a tall tower that leans in the image through perspective still counts
    whole.
    """
    seen = {b: blob for b, blob in agent_blobs.items() if blob is not None}

    def beneath(b: int) -> int | None:
        blob = seen[b]
        best = None
        for o, other in seen.items():
            stacked = o != b and other.cy > blob.cy and abs(other.cx - blob.cx) <= 0.5 * max(blob.width, other.width)
            if stacked and (best is None or other.cy < seen[best].cy):
                best = o
        return best

    link = {b: beneath(b) for b in seen}
    above = {b: 0 for b in seen}
    out: dict[int, list[float]] = {b: [0.0, 0.0, 0.0] for b in agent_blobs}
    for b in seen:
        count, total, o = 0, 0.0, link[b]
        while o is not None and count < len(seen):
            count += 1
            total += half_sizes[o]
            above[o] += 1
            o = link[o]
        out[b][0], out[b][1] = float(count), total
    for b in seen:
        out[b][2] = float(above[b])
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
