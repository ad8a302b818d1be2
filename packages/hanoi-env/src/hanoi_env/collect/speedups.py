"""How a collection writes the same dataset faster than LeRobot's defaults (a switch each)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Speedups"]


@dataclass(frozen=True)
class Speedups:
    """Ways of writing the same dataset faster than LeRobot's defaults; each one off gives
    the plain path (LeRobot's own code, every step rendered), which ``bench/collect_speed.py``
    measures them against.

    ``exact_image_stats``: episode statistics of camera frames from
    :mod:`hanoi_env.collect.frame_stats` (the same values, bit for bit, 20x faster).
    ``light_reopen``: after each episode the dataset is reopened for appending from its
    metadata alone, without LeRobot loading every row so far into an Arrow cache (the same
    files; the full load grows with the dataset). ``skip_unrecorded_renders``: no camera
    renders for steps that are not stored (the reset and seeded arm start of nsm presets;
    rendering only reads the simulation, so every stored frame is the same).
    """

    exact_image_stats: bool = True
    light_reopen: bool = True
    skip_unrecorded_renders: bool = True
