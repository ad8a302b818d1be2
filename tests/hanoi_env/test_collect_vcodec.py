"""The video codec of a collection: default, recorded, kept on reopen and resume, checked."""

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("lerobot")

import av
from collect_kill import kill_after_first_episode_then_resume

from hanoi_env.collect.runner import MANIFEST, CollectionError, collect
from hanoi_env.collect.writer import DEFAULT_VCODEC, check_vcodec

PRESET, EPISODES, SEED, N_BLOCKS = "vla-300", 3, 5, 1  # one-block games: one move each
PROMPT = "Play Towers of Hanoi"
STREAM_CODEC = {"h264": "h264", "hevc": "hevc", "libsvtav1": "av1"}  # encoder -> the stream it writes


def stream_codecs(root: Path) -> set[str]:
    codecs = set()
    for path in sorted((root / "videos").rglob("*.mp4")):
        with av.open(str(path)) as container:
            codecs.add(container.streams.video[0].codec_context.codec.canonical_name)
    return codecs


def tree(root: Path) -> dict[str, str]:
    """Every directory and file under ``root``: ``"dir"`` or the file's SHA-256."""
    return {str(p.relative_to(root)): "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*"))}




@pytest.fixture(scope="module")
def serial(tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """Three episodes with the default codec, the later ones after reopens of the dataset."""
    out = tmp_path_factory.mktemp("vcodec") / "ds"
    summary = collect(out, PRESET, EPISODES, SEED, N_BLOCKS, PROMPT, progress=False, workers=1)
    assert summary.saved == EPISODES
    return out, tree(out)


def test_default_codec_is_recorded_and_used_for_every_episode(serial):
    out, _ = serial
    assert json.loads((out / MANIFEST).read_text())["vcodec"] == DEFAULT_VCODEC
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["features"]["observation.images.image"]["info"]["video.codec"] == STREAM_CODEC[DEFAULT_VCODEC]
    # the second episode is written after the dataset is reopened: it must not fall back to LeRobot's AV1
    assert len(list((out / "videos").rglob("*.mp4"))) >= EPISODES
    assert stream_codecs(out) == {STREAM_CODEC[DEFAULT_VCODEC]}


def test_parallel_video_collection_is_byte_identical_to_serial(serial):
    # the workers encode the MP4s from frames in memory (hanoi_env.collect.video), LeRobot
    # from the PNGs it wrote: the same files
    out, expected = serial
    moved = out.with_name("serial")
    shutil.rmtree(moved, ignore_errors=True)
    out.rename(moved)  # the data files' fingerprints hash the path: collect again at the same one
    try:
        collect(out, PRESET, EPISODES, SEED, N_BLOCKS, PROMPT, progress=False, workers=2)
        assert tree(out) == expected
    finally:
        shutil.rmtree(out, ignore_errors=True)
        moved.rename(out)


def test_killed_parallel_video_collection_resumes_to_the_same_bytes(serial):
    out, expected = serial
    moved = out.with_name("serial")
    shutil.rmtree(moved, ignore_errors=True)
    out.rename(moved)
    args = ["--preset", PRESET, "--episodes", str(EPISODES), "--seed", str(SEED), "--n-blocks", str(N_BLOCKS),
            "--prompt", PROMPT, "--workers", "2", "--out", str(out)]
    try:
        kill_after_first_episode_then_resume(out, args, EPISODES)
        assert tree(out) == expected
    finally:
        shutil.rmtree(out, ignore_errors=True)
        moved.rename(out)


def test_parallel_h264_collection_is_byte_identical_to_serial(tmp_path):
    out = tmp_path / "ds"
    collect(out, PRESET, 2, SEED + 1, N_BLOCKS, PROMPT, progress=False, workers=1, vcodec="h264")
    expected = tree(out)
    assert stream_codecs(out) == {"h264"}
    shutil.rmtree(out)
    collect(out, PRESET, 2, SEED + 1, N_BLOCKS, PROMPT, progress=False, workers=2, vcodec="h264")
    assert tree(out) == expected


def test_resume_keeps_the_codec_it_started_with(tmp_path):
    out = tmp_path / "ds"
    collect(out, PRESET, 1, SEED, N_BLOCKS, PROMPT, progress=False, vcodec="h264")
    with pytest.raises(CollectionError, match="started with h264"):
        collect(out, PRESET, 2, SEED, N_BLOCKS, PROMPT, progress=False, resume=True, vcodec="libsvtav1")
    collect(out, PRESET, 2, SEED, N_BLOCKS, PROMPT, progress=False, resume=True)  # the started codec, not the default
    assert json.loads((out / MANIFEST).read_text())["vcodec"] == "h264"
    assert stream_codecs(out) == {"h264"}
    manifest = json.loads((out / MANIFEST).read_text())
    del manifest["vcodec"]  # a collection from before the codec was a setting: LeRobot's AV1
    (out / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(CollectionError, match="started with libsvtav1"):
        collect(out, PRESET, 3, SEED, N_BLOCKS, PROMPT, progress=False, resume=True, vcodec="h264")


@pytest.mark.parametrize("value", ["libx264", "auto", "av1", ""])
def test_bad_vcodec_is_a_one_line_error(tmp_path, value):
    r = subprocess.run([sys.executable, "-m", "hanoi_env.cli", "collect", "--preset", PRESET, "--out",
                        str(tmp_path / "x"), "--vcodec", value], capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    assert "vcodec must be one of" in r.stderr and "h264" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("value", ["libx264", 264, None])
def test_bad_vcodec_through_the_api(value):
    with pytest.raises(ValueError, match="vcodec must be one of"):
        check_vcodec(value)


def test_vcodec_with_png_frames_is_refused(tmp_path):
    with pytest.raises(CollectionError, match="stores PNG frames"):
        collect(tmp_path / "x", "nsm-50", 1, SEED, N_BLOCKS, progress=False, vcodec="h264")
    assert not (tmp_path / "x").exists()
