"""Our datasets with LeRobot's defaults, and the collection format version."""

import json
import re
from importlib.metadata import requires

import pytest

from hanoi_env.collect.runner import MANIFEST, VERSION, CollectionError, collect


def test_datasets_extra_does_not_install_torchcodec():
    # LeRobot's default video decoder is torchcodec whenever it is importable, and it needs
    # system FFmpeg 4-8 shared libraries; without torchcodec LeRobot falls back to pyav (bundled FFmpeg).
    extra = [r for r in requires("hanoi-env") or [] if re.search(r"extra\s*==\s*['\"]datasets['\"]", r)]
    assert extra, "hanoi-env declares no datasets extra"
    assert not [r for r in extra if r.lower().startswith("torchcodec")]


def test_a_fresh_dataset_reads_with_lerobot_defaults(tmp_path):
    pytest.importorskip("lerobot")
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    out = tmp_path / "ds"
    summary = collect(out, "vla-300", episodes=1, seed=0, n_blocks=1, video=True, progress=False)
    assert summary.saved == 1
    ds = LeRobotDataset("local/hanoi", root=out)  # no video_backend: LeRobot's default
    item = ds[0]
    assert tuple(item["observation.images.image"].shape) == (3, 256, 256)
    assert tuple(item["observation.images.wrist_image"].shape) == (3, 256, 256)


def _fake_collection(out, version):
    out.mkdir(parents=True)
    (out / "meta").mkdir()
    (out / "meta" / "info.json").write_text("{}")
    (out / MANIFEST).write_text(json.dumps({
        "format": "hanoi-collection", "version": version, "generator": "hanoi-env 0.1.0", "preset": "nsm-50",
        "episodes": 2, "seed": 3, "n_blocks": 3, "prompt": None, "video": True}))


@pytest.mark.parametrize("version", [1, VERSION + 1])
def test_resume_refuses_another_collection_version(tmp_path, version):
    out = tmp_path / "old"
    _fake_collection(out, version)
    with pytest.raises(CollectionError, match=rf"version {version}\b.*version {VERSION}\b") as e:
        collect(out, "nsm-50", episodes=2, seed=3, resume=True, progress=False)
    assert ("re-collect" if version < VERSION else "upgrade hanoi-env") in str(e.value)
    assert json.loads((out / MANIFEST).read_text())["version"] == version  # left as it was


def test_show_and_stats_refuse_an_old_collection_version(tmp_path):
    from hanoi_env.collect import viewer

    out = tmp_path / "old"
    _fake_collection(out, 1)
    with pytest.raises(CollectionError, match=rf"version 1\b.*version {VERSION}\b.*re-collect"):
        viewer.stats(out)
    with pytest.raises(CollectionError, match="version 1"):
        viewer.show(out, 0)
