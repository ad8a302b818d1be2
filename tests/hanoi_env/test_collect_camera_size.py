"""The camera size of a collection: the frames' shape, recorded, kept on resume, checked."""

import json
import subprocess
import sys

import pytest

pytest.importorskip("lerobot")

import av

from hanoi_env.collect.runner import MANIFEST, CollectionError, collect

PRESET, SEED, N_BLOCKS = "vla-300", 5, 1  # one-block games: one move each
SIZE = 64


def video_sizes(root) -> set[tuple[int, int]]:
    sizes = set()
    for path in sorted((root / "videos").rglob("*.mp4")):
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            sizes.add((stream.width, stream.height))
    return sizes


def test_frames_have_the_camera_size_and_the_manifest_says_it(tmp_path):
    out = tmp_path / "ds"
    collect(out, PRESET, 1, SEED, N_BLOCKS, progress=False, workers=2, camera_size=SIZE)
    info = json.loads((out / "meta" / "info.json").read_text())
    for key in ("observation.images.image", "observation.images.wrist_image"):
        assert info["features"][key]["shape"] == [SIZE, SIZE, 3]
    assert video_sizes(out) == {(SIZE, SIZE)}
    assert json.loads((out / MANIFEST).read_text())["camera_size"] == SIZE


def test_resume_keeps_the_camera_size_it_started_with(tmp_path):
    out = tmp_path / "ds"
    collect(out, PRESET, 1, SEED, N_BLOCKS, progress=False, camera_size=SIZE)
    with pytest.raises(CollectionError, match=f"started with {SIZE}"):
        collect(out, PRESET, 2, SEED, N_BLOCKS, progress=False, resume=True, camera_size=256)
    collect(out, PRESET, 2, SEED, N_BLOCKS, progress=False, resume=True)  # the started size, not the default
    assert video_sizes(out) == {(SIZE, SIZE)}
    manifest = json.loads((out / MANIFEST).read_text())
    del manifest["camera_size"]  # a collection from before the size was a setting: 256
    (out / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(CollectionError, match="started with 256"):
        collect(out, PRESET, 3, SEED, N_BLOCKS, progress=False, resume=True, camera_size=SIZE)


@pytest.mark.parametrize("value", [8, 4096, True, 64.0, "64"])
def test_bad_camera_size_through_the_api(tmp_path, value):
    with pytest.raises(CollectionError, match="camera size must be an integer from 16 to 2048"):
        collect(tmp_path / "x", PRESET, 1, SEED, N_BLOCKS, progress=False, camera_size=value)
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("value", ["8", "big", "3000", ""])
def test_bad_camera_size_is_a_one_line_error(tmp_path, value):
    r = subprocess.run([sys.executable, "-m", "hanoi_env.cli", "collect", "--preset", PRESET, "--out",
                        str(tmp_path / "x"), "--camera-size", value], capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    assert "--camera-size" in r.stderr and "16 to 2048" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()
