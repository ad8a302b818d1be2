"""LeRobot's per-episode statistics, with an exact fast path for 8-bit camera frames.

LeRobot 0.4.4 (``lerobot.datasets.compute_stats.compute_episode_stats``) samples about a
hundred frames per camera and episode and feeds their 6.5 million pixel values per channel
to ``RunningQuantileStats``: ``np.mean``/``np.min``/``np.max`` over a strided column and
``np.histogram`` with 5,000 explicit bin edges, which sorts every value. That is 0.9 s
per camera and 200-frame episode here, 8-9 ms per collected frame, about a sixth of a
serial collection.

Frames are ``uint8``, so all of it follows from each channel's 256-value count
(``np.bincount``): the sums behind the mean and the mean of squares are integer sums,
exact in float64 in any order (LeRobot's ``batch ** 2`` wraps around in ``uint8``, and so
does this); min and max are the first and last values present; and ``np.histogram`` of
the 256 values weighted by their counts puts each value in the bin the unweighted call
puts it in (the same ``searchsorted`` rule), with counts that are exact integers in
float64. The quantiles then come from LeRobot's own ``RunningQuantileStats`` with those
fields filled in. The result is equal bit for bit (``tests/hanoi_env/test_collect_speed.py``
compares every statistic with LeRobot's on rendered frames and on random ones); anything
that is not ``uint8`` images goes through LeRobot's code unchanged. Written by hand
because LeRobot has no integer path and its statistics are part of the dataset's bytes.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["compute_episode_stats", "image_feature_stats", "normalised_image_stats"]


def image_feature_stats(images: np.ndarray) -> dict[str, np.ndarray]:
    """``get_feature_stats(images, axis=(0, 2, 3), keepdims=True)`` for (N, C, H, W) uint8 frames."""
    from lerobot.datasets import compute_stats as cs

    if images.dtype != np.uint8 or images.ndim != 4 or images.shape[0] * images.shape[2] * images.shape[3] < 2:
        return cs.get_feature_stats(images, axis=(0, 2, 3), keepdims=True)
    n, channels = images.shape[0], images.shape[1]
    values = np.arange(256)
    squares = (values.astype(np.uint8) ** 2).astype(np.float64)  # uint8 wrap-around, as batch ** 2
    counts = [np.bincount(images[:, c].ravel(), minlength=256) for c in range(channels)]
    pixels = int(counts[0].sum())
    running = cs.RunningQuantileStats()
    running._count = pixels
    running._mean = np.array([float(np.dot(k, values)) for k in counts]) / pixels
    running._mean_of_squares = np.array([float(np.dot(k, squares)) for k in counts]) / pixels
    running._min = np.array([np.flatnonzero(k)[0] for k in counts], dtype=np.uint8)
    running._max = np.array([np.flatnonzero(k)[-1] for k in counts], dtype=np.uint8)
    bins = running._num_quantile_bins
    running._bin_edges = [np.linspace(running._min[c] - 1e-10, running._max[c] + 1e-10, bins + 1)
                          for c in range(channels)]
    running._histograms = [np.zeros(bins) + np.histogram(values, bins=running._bin_edges[c], weights=counts[c])[0]
                           for c in range(channels)]
    stats = running.get_statistics()
    stats["count"] = np.array([n])
    return {k: v if k == "count" else v.reshape(1, -1, 1, 1) for k, v in stats.items()}


def normalised_image_stats(images: np.ndarray) -> dict[str, np.ndarray]:
    """An image feature's entry in LeRobot's episode statistics, from its sampled (N, C, H, W) frames."""
    raw = image_feature_stats(images)
    return {k: v if k == "count" else np.squeeze(v / 255.0, axis=0) for k, v in raw.items()}


def compute_episode_stats(episode_data: Mapping[str, Any], features: Mapping[str, dict],
                          quantile_list: list[float] | None = None,
                          given: Mapping[str, dict[str, np.ndarray]] | None = None) -> dict:
    """LeRobot's ``compute_episode_stats`` (same keys, order and values), image features fast.

    ``given``: entries already computed for some camera features (a worker's, from the
    frames it encoded: :func:`hanoi_env.collect.video.video_stats`), used as they are."""
    from lerobot.datasets import compute_stats as cs

    given = given or {}
    if quantile_list is not None and list(quantile_list) != cs.DEFAULT_QUANTILES:
        if given:
            raise ValueError("given statistics are for LeRobot's default quantiles")
        return cs.compute_episode_stats(dict(episode_data), dict(features), quantile_list)
    stats = {}
    for key, data in episode_data.items():
        dtype = features[key]["dtype"]
        if dtype == "string":
            continue
        if key in given:
            stats[key] = dict(given[key])
        elif dtype in ("image", "video"):
            stats[key] = normalised_image_stats(cs.sample_images(data))
        else:
            stats.update(cs.compute_episode_stats({key: data}, {key: features[key]}))
    return stats
