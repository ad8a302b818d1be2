"""Colour segmentation of the blocks in one camera image (OpenCV).

Each block face is black with a disc of the block's colour (hanoi-env's textures), so a
block shows in an image as a saturated, bright blob of one hue. Thresholds in OpenCV's HSV
(hue 0-180): saturation >= 110 and value >= 60 keep the discs and drop the robot, the
table, the area frames, the black faces and the wood floor (saturation <= 50 in agentview
frames of the nsm-50 collection). Hue windows per colour name below; red wraps around 0.
A learned detector (the paper used YOLO) buys nothing here: seven known, flat colours.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["COLOUR_HUES", "Blob", "UnknownColourError", "find_blob", "hsv"]

# colour name -> list of (low, high) OpenCV hue windows
COLOUR_HUES: dict[str, list[tuple[int, int]]] = {
    "red": [(0, 8), (172, 180)],
    "orange": [(10, 16)],  # block 6, rendered at hue 12-13
    "yellow": [(18, 34)],
    "green": [(50, 78)],
    "cyan": [(82, 97)],  # block 7, rendered at hue 90
    "blue": [(100, 126)],
    "purple": [(130, 162)],
}
MIN_SATURATION = 110
MIN_VALUE = 60
MIN_PIXELS = 4


class UnknownColourError(ValueError):
    """A block colour this perception has no hue window for."""


@dataclass(frozen=True)
class Blob:
    """The largest connected region of one colour: centre and box in pixels, its area."""

    cx: float
    cy: float
    width: float
    height: float
    area: float

    def features(self, size: int) -> list[float]:
        """[found, cx, cy, w, h, area] normalised by the image size."""
        return [1.0, self.cx / size, self.cy / size, self.width / size, self.height / size, self.area / size**2]


MISSING = [0.0, -1.0, -1.0, 0.0, 0.0, 0.0]


def hsv(image_rgb: np.ndarray) -> np.ndarray:
    """The image in OpenCV's HSV (computed once per frame, shared by all colours)."""
    return cv2.cvtColor(np.ascontiguousarray(image_rgb), cv2.COLOR_RGB2HSV)


def colour_mask(hsv_image: np.ndarray, colour: str) -> np.ndarray:
    try:
        windows = COLOUR_HUES[colour]
    except KeyError:
        raise UnknownColourError(f"no hue window for colour {colour!r}; known: {sorted(COLOUR_HUES)}") from None
    mask = None
    for lo, hi in windows:
        m = cv2.inRange(hsv_image, (lo, MIN_SATURATION, MIN_VALUE), (hi, 255, 255))
        mask = m if mask is None else cv2.bitwise_or(mask, m)
    return mask


def find_blob(hsv_image: np.ndarray, colour: str) -> Blob | None:
    """The largest blob of ``colour`` (None when fewer than ``MIN_PIXELS`` pixels show)."""
    mask = colour_mask(hsv_image, colour)
    n, _, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return None
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    area = float(stats[k, cv2.CC_STAT_AREA])
    if area < MIN_PIXELS:
        return None
    return Blob(float(centroids[k, 0]), float(centroids[k, 1]), float(stats[k, cv2.CC_STAT_WIDTH]),
                float(stats[k, cv2.CC_STAT_HEIGHT]), area)
