"""The video encoding of a collection: default, recorded, kept on reopen and resume, checked."""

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

from hanoi_env.collect.codecs import DEFAULT_VIDEO_ENCODING, check_vcodec, video_encoding
from hanoi_env.collect.runner import MANIFEST, CollectionError, collect
from hanoi_env.collect.writer import DEFAULT_VCODEC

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


def x264_settings(root: Path) -> set[bytes]:
    """The settings line x264 writes into each of ``root``'s MP4s (its SEI message)."""
    lines = set()
    for path in sorted((root / "videos").rglob("*.mp4")):
        data = path.read_bytes()
        start = data.index(b"x264 - core")
        lines.add(data[start:data.index(b"\x00", start)])
    return lines


def test_default_encoding_is_recorded_and_used_for_every_episode(serial):
    out, _ = serial
    manifest = json.loads((out / MANIFEST).read_text())
    assert (manifest["vcodec"], manifest["crf"], manifest["encoder_preset"]) == ("h264", 18, "ultrafast")
    assert DEFAULT_VIDEO_ENCODING.vcodec == DEFAULT_VCODEC == "h264"
    # x264 names its rate factor and the ultrafast preset's choices (no CABAC, no B-frames) in every file
    (settings,) = x264_settings(out)
    assert b"crf=18.0" in settings and b"cabac=0" in settings and b"bframes=0" in settings, settings
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["features"]["observation.images.image"]["info"]["video.codec"] == STREAM_CODEC[DEFAULT_VCODEC]
    # the second episode is written after the dataset is reopened: it must not fall back to LeRobot's AV1
    assert len(list((out / "videos").rglob("*.mp4"))) >= EPISODES
    assert stream_codecs(out) == {STREAM_CODEC[DEFAULT_VCODEC]}


def test_parallel_video_collection_is_byte_identical_to_serial(serial):
    # both encode the MP4s from frames in memory (hanoi_env.collect.video): the workers in
    # their processes, the serial collection in its own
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


@pytest.mark.parametrize("vcodec", ["libsvtav1", "h264"])
def test_parallel_collection_with_lerobots_encoding_is_byte_identical_to_serial(tmp_path, vcodec):
    # a codec alone is LeRobot's encoding of it: the serial collection is LeRobot's own path
    # (PNGs written, then encoded by encode_video_frames), the workers encode from memory
    out = tmp_path / "ds"
    collect(out, PRESET, 2, SEED + 1, N_BLOCKS, PROMPT, progress=False, workers=1, vcodec=vcodec)
    expected = tree(out)
    assert stream_codecs(out) == {STREAM_CODEC[vcodec]}
    manifest = json.loads((out / MANIFEST).read_text())
    assert (manifest["vcodec"], manifest["crf"], manifest["encoder_preset"]) == (vcodec, 30, None)
    if vcodec == "h264":
        assert all(b"crf=30.0" in line for line in x264_settings(out))
    shutil.rmtree(out)
    collect(out, PRESET, 2, SEED + 1, N_BLOCKS, PROMPT, progress=False, workers=2, vcodec=vcodec)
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
    with pytest.raises(CollectionError, match="started with libsvtav1, crf 30"):
        collect(out, PRESET, 3, SEED, N_BLOCKS, PROMPT, progress=False, resume=True, vcodec="h264")


def test_resume_keeps_the_crf_and_preset_it_started_with(tmp_path):
    out = tmp_path / "ds"
    collect(out, PRESET, 1, SEED, N_BLOCKS, PROMPT, progress=False, crf=24)  # the default h264, ultrafast
    with pytest.raises(CollectionError, match=r"crf 30, but .* started with h264, crf 24, preset ultrafast"):
        collect(out, PRESET, 2, SEED, N_BLOCKS, PROMPT, progress=False, resume=True, crf=30)
    with pytest.raises(CollectionError, match="encoder preset medium"):
        collect(out, PRESET, 2, SEED, N_BLOCKS, PROMPT, progress=False, resume=True, encoder_preset="medium")
    collect(out, PRESET, 2, SEED, N_BLOCKS, PROMPT, progress=False, resume=True, crf=24)
    assert all(b"crf=24.0" in line for line in x264_settings(out))
    manifest = json.loads((out / MANIFEST).read_text())
    assert (manifest["crf"], manifest["encoder_preset"]) == (24, "ultrafast")


@pytest.mark.parametrize(("args", "message"), [
    (["--crf", "52"], "crf must be an integer from 0 to 51 for h264, got 52"),
    (["--vcodec", "libsvtav1", "--crf", "0"], "crf must be an integer from 1 to 63 for libsvtav1"),
    (["--encoder-preset", "quick"], "encoder preset for h264 must be one of ultrafast, superfast"),
    (["--vcodec", "libsvtav1", "--encoder-preset", "14"], "encoder preset for libsvtav1 must be one of 0, 1"),
])
def test_bad_crf_or_preset_is_a_one_line_error(tmp_path, args, message):
    r = subprocess.run([sys.executable, "-m", "hanoi_env.cli", "collect", "--preset", PRESET, "--out",
                        str(tmp_path / "x"), *args], capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    assert message in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()


def test_video_encoding_fills_in_from_the_default_or_lerobots():
    assert video_encoding() == DEFAULT_VIDEO_ENCODING
    assert video_encoding(crf=20) == DEFAULT_VIDEO_ENCODING.__class__("h264", 20, "ultrafast")
    lerobot_av1 = video_encoding("libsvtav1")
    assert (lerobot_av1.crf, lerobot_av1.preset, lerobot_av1.is_lerobots) == (30, None, True)
    assert video_encoding("libsvtav1", preset=13).preset == "13"
    assert not DEFAULT_VIDEO_ENCODING.is_lerobots
    with pytest.raises(ValueError, match="crf must be an integer"):
        video_encoding(crf=True)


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


@pytest.mark.parametrize("option", [{"vcodec": "h264"}, {"crf": 20}, {"encoder_preset": "fast"}])
def test_video_encoding_with_png_frames_is_refused(tmp_path, option):
    with pytest.raises(CollectionError, match="applies to video features; this collection stores PNG frames"):
        collect(tmp_path / "x", "nsm-50", 1, SEED, N_BLOCKS, progress=False, **option)
    assert not (tmp_path / "x").exists()
