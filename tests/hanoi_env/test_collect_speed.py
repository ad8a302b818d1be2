"""Faster collection, same data: exact image statistics, light reopen, unrendered arm starts, PNG level."""

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("lerobot")

from lerobot.datasets import compute_stats as lerobot_stats

from hanoi_env.collect.frame_stats import compute_episode_stats, image_feature_stats
from hanoi_env.collect.runner import MANIFEST, CollectionError, collect
from hanoi_env.collect.speedups import Speedups

PRESET, EPISODES, SEED, N_BLOCKS = "nsm-50", 2, 3, 1  # two short single-block demonstrations


def tree(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*"))}


def assert_same_stats(expected: dict, got: dict) -> None:
    assert list(expected) == list(got)
    for key in expected:
        assert expected[key].dtype == got[key].dtype and expected[key].shape == got[key].shape, key
        assert np.array_equal(expected[key], got[key]), key


def frames() -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    cases = [rng.integers(0, 256, (30, 3, 24, 24), dtype=np.uint8),  # every value
             rng.integers(100, 104, (12, 3, 16, 16), dtype=np.uint8),  # a narrow range
             np.full((5, 3, 8, 8), 7, np.uint8)]  # a constant channel: min == max
    scene = np.zeros((8, 3, 64, 64), np.uint8)
    scene[:, 0] = np.linspace(0, 255, 64).astype(np.uint8)
    scene[:, 2, 20:40] = 200
    return [*cases, scene]


@pytest.mark.parametrize("case", range(4))
def test_image_stats_equal_lerobots_bit_for_bit(case):
    images = frames()[case]
    expected = lerobot_stats.get_feature_stats(images, axis=(0, 2, 3), keepdims=True)
    assert_same_stats(expected, image_feature_stats(images))


def test_not_uint8_images_go_through_lerobot():
    images = np.random.default_rng(1).random((4, 3, 8, 8)).astype(np.float32)
    assert_same_stats(lerobot_stats.get_feature_stats(images, axis=(0, 2, 3), keepdims=True),
                      image_feature_stats(images))


def test_episode_stats_equal_lerobots_on_written_frames(tmp_path):
    import PIL.Image

    rng = np.random.default_rng(2)
    paths = []
    for i in range(150):  # more than LeRobot's 100 samples: its sampling is used as it is
        path = tmp_path / f"frame-{i:06d}.png"
        PIL.Image.fromarray(rng.integers(0, 256, (20, 20, 3), dtype=np.uint8)).save(path)
        paths.append(str(path))
    episode = {"observation.images.image": paths, "observation.state": rng.random((150, 8)).astype(np.float32),
               "index": np.arange(150), "task": ["pick"] * 150}
    features = {"observation.images.image": {"dtype": "image"}, "observation.state": {"dtype": "float32"},
                "index": {"dtype": "int64"}, "task": {"dtype": "string"}}
    expected = lerobot_stats.compute_episode_stats(episode, features)
    got = compute_episode_stats(episode, features)
    assert list(expected) == list(got)
    for key in expected:
        assert_same_stats(expected[key], got[key])


@pytest.fixture(scope="module")
def baseline(tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """A collection with every speed-up off (LeRobot's own statistics, full reopens, every
    step rendered), at PNG level 1; tests collect again into the same path (the data files'
    fingerprints hash it)."""
    out = tmp_path_factory.mktemp("speed") / "ds"
    collect(out, PRESET, EPISODES, SEED, N_BLOCKS, progress=False, png_level=1,
            speedups=Speedups(exact_image_stats=False, light_reopen=False, skip_unrecorded_renders=False))
    files = tree(out)
    shutil.rmtree(out)
    return out, files


def test_speedups_write_the_same_bytes(baseline):
    out, expected = baseline
    shutil.rmtree(out, ignore_errors=True)
    summary = collect(out, PRESET, EPISODES, SEED, N_BLOCKS, progress=False, png_level=1)
    assert summary.saved == EPISODES
    assert json.loads((out / MANIFEST).read_text())["png_level"] == 1
    assert tree(out) == expected


def test_png_level_changes_bytes_not_pixels(baseline, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    out, _ = baseline
    shutil.rmtree(out, ignore_errors=True)
    collect(out, PRESET, EPISODES, SEED, N_BLOCKS, progress=False, png_level=1, workers=1)
    other = tmp_path / "level6"
    collect(other, PRESET, EPISODES, SEED, N_BLOCKS, progress=False, png_level=6, workers=1)
    fast, slow = LeRobotDataset("a", root=out), LeRobotDataset("b", root=other)
    assert len(fast) == len(slow)
    for i in (0, len(fast) // 2, len(fast) - 1):
        for key in ("observation.images.image", "observation.images.wrist_image"):
            assert np.array_equal(fast[i][key].numpy(), slow[i][key].numpy())
    data = sorted((out / "data").rglob("*.parquet"))[0].read_bytes()
    assert data != sorted((other / "data").rglob("*.parquet"))[0].read_bytes()
    shutil.rmtree(out)


def test_resume_keeps_the_png_level_it_started_with(tmp_path):
    out = tmp_path / "ds"
    collect(out, PRESET, 1, SEED, N_BLOCKS, progress=False, png_level=3)
    with pytest.raises(CollectionError, match="started at level 3"):
        collect(out, PRESET, 2, SEED, N_BLOCKS, progress=False, resume=True, png_level=1)
    manifest = json.loads((out / MANIFEST).read_text())
    del manifest["png_level"]  # a collection from before the level was a setting: LeRobot's 6
    (out / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(CollectionError, match="started at level 6"):
        collect(out, PRESET, 2, SEED, N_BLOCKS, progress=False, resume=True, png_level=3)


@pytest.mark.parametrize("value", ["10", "-1", "fast"])
def test_bad_png_level_is_a_one_line_error(tmp_path, value):
    r = subprocess.run([sys.executable, "-m", "hanoi_env.cli", "collect", "--preset", PRESET, "--out",
                        str(tmp_path / "x"), "--png-level", value], capture_output=True, text=True)
    assert r.returncode == 2 and "--png-level" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("value", [10, -1, True, 1.5])
def test_bad_png_level_through_the_api_is_a_collection_error(tmp_path, value):
    with pytest.raises(CollectionError, match="png_level must be an integer from 0 to 9"):
        collect(tmp_path / "x", PRESET, 1, SEED, N_BLOCKS, progress=False, png_level=value)


def test_png_level_with_video_is_refused(tmp_path):
    with pytest.raises(CollectionError, match="stores video"):
        collect(tmp_path / "x", "vla-300", 1, SEED, N_BLOCKS, progress=False, png_level=1)
