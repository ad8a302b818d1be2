"""The progress tracker follows a released block until it lands (no lost places)."""

from __future__ import annotations

import numpy as np

from hanoi_env.detector import ProgressTracker, WorldView
from hanoi_env.task import BLOCKS, Configuration

AREA = {"left": np.array([0.0, -0.2, 0.801]), "middle": np.array([0.0, 0.0, 0.801]),
        "right": np.array([0.0, 0.2, 0.801])}


def _view(pos: dict[int, np.ndarray], grasped=(), speed: float = 0.0) -> WorldView:
    return WorldView(block_pos=pos, block_speed={b: speed for b in pos}, area_pos=AREA,
                     grasped=frozenset(grasped), finger_gap=0.08)


def _resting(area: str, b: int, under: int | None = None, lift: float = 0.0) -> np.ndarray:
    base = AREA[area][2] if under is None else 0.801 + 2 * BLOCKS[under].half_size
    return np.array([AREA[area][0], AREA[area][1], base + BLOCKS[b].half_size + lift])


def test_a_block_let_go_above_its_support_counts_once_it_lands():
    initial = Configuration.from_mapping({"left": [2], "middle": [], "right": [4]})
    goal = Configuration.from_mapping({"left": [], "middle": [], "right": [4, 2]})
    tracker = ProgressTracker(initial, goal)
    four = _resting("right", 4)
    tracker.update(_view({2: _resting("left", 2), 4: four}))
    tracker.update(_view({2: _resting("right", 2, under=4, lift=0.03), 4: four}, grasped=[2]))
    assert tracker.held == 2
    # let go 8 mm above block 4, already slow: on nothing yet (dz above the on() band)
    high = _resting("right", 2, under=4, lift=0.008)
    assert high[2] - four[2] > 0.055
    tracker.update(_view({2: high, 4: four}, speed=0.01))
    assert tracker.held is None and not tracker.success
    # it lands a few steps later
    tracker.update(_view({2: _resting("right", 2, under=4), 4: four}, speed=0.03))
    tracker.update(_view({2: _resting("right", 2, under=4), 4: four}))
    assert tracker.config == goal and tracker.success
    assert tracker.landing is None


def test_a_pending_landing_is_dropped_when_the_block_is_grasped_again():
    initial = Configuration.from_mapping({"left": [2], "middle": [], "right": [4]})
    goal = Configuration.from_mapping({"left": [], "middle": [], "right": [4, 2]})
    tracker = ProgressTracker(initial, goal)
    four = _resting("right", 4)
    tracker.update(_view({2: _resting("left", 2, lift=0.05), 4: four}, grasped=[2]))
    tracker.update(_view({2: _resting("middle", 2, lift=0.05), 4: four}, speed=0.01))  # in the air
    assert tracker.landing == 2 and tracker.config == initial
    tracker.update(_view({2: _resting("middle", 2, lift=0.05), 4: four}, grasped=[2]))
    assert tracker.held == 2 and tracker.landing is None
