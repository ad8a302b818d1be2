"""The video encoders a collection may use (no simulator import: the CLI checks ``--vcodec`` with it)."""

from __future__ import annotations

import os

__all__ = ["DEFAULT_VCODEC", "LEROBOT_VCODEC", "SOFTWARE_VCODECS", "check_vcodec", "quiet_encoders"]

LEROBOT_VCODEC = "libsvtav1"  # LeRobot 0.4.4's encoder for video features (AV1)
DEFAULT_VCODEC = LEROBOT_VCODEC  # AV1: h264 at the same crf loses quality (docs/BENCHMARKS.md "Video codecs")
SOFTWARE_VCODECS = ("h264", "hevc", "libsvtav1")  # LeRobot's software encoders (PyAV ships them)


def check_vcodec(vcodec: object) -> str:
    """``vcodec`` if LeRobot encodes with it and this machine's PyAV has the encoder, else ``ValueError``.

    ``"auto"`` (LeRobot's pick of a hardware encoder) is refused: a collection's codec is
    recorded in its manifest and must be the same on every machine that resumes it."""
    from lerobot.datasets.video_utils import VALID_VIDEO_CODECS

    choices = sorted(VALID_VIDEO_CODECS - {"auto"})
    if not isinstance(vcodec, str) or vcodec not in choices:
        raise ValueError(f"vcodec must be one of {', '.join(choices)} (LeRobot's encoders; software: "
                         f"{', '.join(SOFTWARE_VCODECS)}), got {vcodec!r}")
    import av

    try:
        av.codec.Codec(vcodec, "w")
    except Exception as e:  # av.codec.codec.UnknownCodecError and friends
        raise ValueError(f"vcodec {vcodec!r}: this machine's PyAV has no such encoder ({e}); "
                         f"the software ones are {', '.join(SOFTWARE_VCODECS)}") from None
    return vcodec


def quiet_encoders() -> None:
    """Keep the encoders' informational lines off the terminal in this process.

    LeRobot's ``encode_video_frames`` hands FFmpeg's logging back to FFmpeg's own printer,
    which prints x264's settings and statistics (about 15 lines per video) at FFmpeg's
    default level; SVT-AV1 prints its configuration through its own logger, and a warning per
    video that LeRobot's preset 12 is its 10. A 300-episode collection would print about
    9,000 such lines. FFmpeg's level is set to warning (process-wide) and ``SVT_LOG`` to 1
    (SVT's errors only) unless already set.
    """
    import av.logging

    av.logging.set_libav_level(av.logging.WARNING)
    os.environ.setdefault("SVT_LOG", "1")
