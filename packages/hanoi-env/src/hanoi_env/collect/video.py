"""An episode's camera video made from frames in memory, as LeRobot makes it from PNG files.

In a video collection LeRobot 0.4.4 writes every camera frame as a temporary PNG
(``add_frame``), reads a sample of them back for the episode's statistics
(``compute_episode_stats``) and encodes the MP4 from all of them when the episode is saved
(``encode_video_frames``, in the writer process). A parallel collection's workers
(:mod:`hanoi_env.collect.parallel`) hold an episode's frames in memory: they encode the same
MP4 from them here (:func:`encode_video`) and compute the same statistics from the same
sampled frames (:func:`video_stats`), so the writer process only moves the file into the
dataset. No PNG is encoded, written or decoded, and the encoding runs in the workers.

Written here because LeRobot has no entry point that encodes arrays with its options (its
streaming encoder computes other statistics, over every frame): :func:`encode_video` makes
``encode_video_frames``'s calls in its order with its defaults (GOP 2, yuv420p, the codec
options of ``_get_codec_options``) and the encoding's crf and preset, and a PNG frame decodes
to exactly the array it was made of, so for LeRobot's own encoding the encoder sees the same
pixels and writes the same bytes. The tests compare a parallel video collection with a
serial one (LeRobot's own path) file by file. An encoding LeRobot's ``save_episode`` cannot
make (another crf or preset: :class:`~hanoi_env.collect.codecs.VideoEncoding`) is made here in
the serial collection too.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hanoi_env.collect.codecs import VideoEncoding

__all__ = ["encode_video", "video_stats"]

# encode_video_frames' defaults in LeRobot 0.4.4, which save_episode uses
GOP, PIX_FMT = 2, "yuv420p"


def encode_video(frames: Sequence[np.ndarray], path: Path, fps: int, encoding: VideoEncoding | str,
                 encoder_threads: int | None = None) -> None:
    """Encode ``frames`` (H x W x 3 uint8, RGB) into the MP4 ``path`` as LeRobot's
    ``encode_video_frames`` encodes the same frames read from PNG files (``encoding``: a
    codec name means LeRobot's encoding of it)."""
    import av
    from lerobot.datasets.video_utils import resolve_vcodec

    if len(frames) == 0:
        raise ValueError(f"no frames to encode into {path}")
    if isinstance(encoding, str):
        encoding = VideoEncoding(encoding)
    vcodec = resolve_vcodec(encoding.vcodec)
    options = VideoEncoding(vcodec, encoding.crf, encoding.preset).codec_options(GOP)
    if encoder_threads is not None:
        if vcodec == "libsvtav1":
            options["svtav1-params"] = f"lp={encoder_threads}"
        else:
            options["threads"] = str(encoder_threads)
    height, width = frames[0].shape[:2]
    logging.getLogger("libav").setLevel(av.logging.WARNING)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), "w") as output:
        stream = output.add_stream(vcodec, fps, options=options)
        stream.pix_fmt = PIX_FMT
        stream.width = width
        stream.height = height
        for frame in frames:
            packet = stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24"))
            if packet:
                output.mux(packet)
        packet = stream.encode()
        if packet:
            output.mux(packet)
    av.logging.restore_default_callback()


def video_stats(frames: Sequence[np.ndarray]) -> dict[str, np.ndarray]:
    """The episode statistics LeRobot's ``compute_episode_stats`` gives a camera feature of
    ``frames`` (H x W x 3 uint8): the same sampled frames (``sample_indices``), downsampled
    as LeRobot does, normalised to [0, 1]; equal bit for bit (:mod:`frame_stats`)."""
    from lerobot.datasets import compute_stats as cs

    from hanoi_env.collect.frame_stats import normalised_image_stats

    sampled = [cs.auto_downsample_height_width(np.transpose(frames[i], (2, 0, 1)))
               for i in cs.sample_indices(len(frames))]
    return normalised_image_stats(np.stack(sampled))
