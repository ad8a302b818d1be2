"""Observation preprocessing for pi0-family policies.

pi0 (openpi, LeRobot) takes square 224x224 images resized *with padding* (aspect ratio
kept, black bars), the proprioceptive state and a language prompt. This module turns a
``HanoiRobosuite-v0`` observation (a Gymnasium ``Dict`` observation with
``agentview_image``, ``wrist_image``, ``state``) into the LeRobot feature names the
datasets of this project use: ``observation.images.image``,
``observation.images.wrist_image``, ``observation.state`` and ``task``.

It only depends on the documented observation keys, never on ``hanoi_env``.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from PIL import Image

__all__ = ["PI0_IMAGE_SIZE", "resize_with_pad", "to_lerobot_frame"]

PI0_IMAGE_SIZE = 224
_IMAGE_KEYS = {"agentview_image": "observation.images.image", "wrist_image": "observation.images.wrist_image"}


def resize_with_pad(image: np.ndarray, height: int = PI0_IMAGE_SIZE, width: int = PI0_IMAGE_SIZE) -> np.ndarray:
    """Resize a uint8 HxWx3 image to fit ``height`` x ``width``, padding with black.

    The image keeps its aspect ratio and is centred, as openpi's ``resize_with_pad`` does.
    """
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"expected a uint8 HxWx3 image, got dtype {image.dtype} and shape {image.shape}")
    h, w = image.shape[:2]
    if (h, w) == (height, width):  # already the policy's input size: the pixels as they are
        return image
    scale = min(height / h, width / w)
    new_h, new_w = max(1, round(h * scale)), max(1, round(w * scale))
    resized = np.asarray(Image.fromarray(image).resize((new_w, new_h), Image.Resampling.BILINEAR))
    out = np.zeros((height, width, 3), np.uint8)
    top, left = (height - new_h) // 2, (width - new_w) // 2
    out[top : top + new_h, left : left + new_w] = resized
    return out


def to_lerobot_frame(obs: Mapping[str, np.ndarray], task: str, image_size: int = PI0_IMAGE_SIZE) -> dict:
    """Map an environment observation to LeRobot/pi0 inputs (images resized with padding)."""
    missing = [k for k in (*_IMAGE_KEYS, "state") if k not in obs]
    if missing:
        raise KeyError(f"observation lacks {missing}; it has {sorted(obs)}")
    if not isinstance(task, str) or not task:
        raise ValueError("task must be a non-empty command string")
    frame = {dst: resize_with_pad(np.asarray(obs[src]), image_size, image_size) for src, dst in _IMAGE_KEYS.items()}
    state = np.asarray(obs["state"], dtype=np.float32)
    if state.shape != (8,):
        raise ValueError(f"state must have shape (8,), got {state.shape}")
    frame["observation.state"] = state
    frame["task"] = task
    return frame
