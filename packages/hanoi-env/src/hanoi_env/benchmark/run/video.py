"""MP4 recording of an episode: agentview and wrist camera side by side, command overlaid.

OpenCV's ``mp4v`` codec (no ffmpeg needed), 20 frames per second (the control rate), one
frame per control step after the reset frame. The overlay is the detector's current
command (what a planner-guided agent would be told), in a white band above the images.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from hanoi_env.spec import CAMERA_KEYS, CONTROL_FREQ

__all__ = ["VIDEO_CAMERAS", "EpisodeVideo"]

VIDEO_CAMERAS = CAMERA_KEYS  # side by side, in this order
_BAND = 22


class EpisodeVideo:
    """Writes frames to ``path`` (parent folders created); call :meth:`close` at the end."""

    def __init__(self, path: Path | str, fps: int = CONTROL_FREQ) -> None:
        self.path = Path(path)
        self.fps = fps
        self.frames = 0
        self._writer = None

    def _open(self, width: int, height: int) -> None:
        import cv2

        self.path.parent.mkdir(parents=True, exist_ok=True)
        writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (width, height))
        if not writer.isOpened():
            raise OSError(f"OpenCV cannot write an mp4v video to {self.path}")
        self._writer = writer

    def write(self, observation: Mapping[str, np.ndarray], text: str | None) -> None:
        """Append one frame built from the two camera images of ``observation``."""
        import cv2

        images = [observation[k] for k in VIDEO_CAMERAS if k in observation]
        if not images:
            raise ValueError(f"no camera image to record: the env must render {VIDEO_CAMERAS}")
        row = np.concatenate(images, axis=1)
        frame = np.full((row.shape[0] + _BAND, row.shape[1], 3), 255, np.uint8)
        frame[_BAND:] = row
        if text:
            scale = 0.45 if row.shape[1] >= 400 else 0.3
            cv2.putText(frame, text, (4, _BAND - 7), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1, cv2.LINE_AA)
        if self._writer is None:
            self._open(frame.shape[1], frame.shape[0])
        self._writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))  # type: ignore[union-attr]
        self.frames += 1

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None
