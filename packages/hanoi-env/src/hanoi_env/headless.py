"""Headless OpenGL default for MuJoCo, applied before mujoco is imported."""

from __future__ import annotations

import os


def configure_headless_gl() -> None:
    """Default ``MUJOCO_GL`` to ``egl`` on a machine without a display; never override.

    MuJoCo reads ``MUJOCO_GL`` when it is first imported, so ``hanoi_env`` calls this
    before anything imports mujoco. A value the user set is always kept.
    """
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"
    if os.environ.get("MUJOCO_GL") in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
