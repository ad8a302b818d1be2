"""The video encodings a collection may use (no simulator import: the CLI checks them with it).

An encoding is LeRobot's codec name, a constant rate factor (crf) and the encoder's speed
preset. LeRobot 0.4.4 encodes every video feature at crf 30 with SVT-AV1's preset 12 (the
encoder's own default preset for the others), GOP 2, yuv420p: :data:`LEROBOT_CRF` and a
``preset`` of None here. A collection's default is :data:`DEFAULT_VIDEO_ENCODING`, h264 at
crf 18 with x264's ``ultrafast`` preset: about a tenth of AV1's encoding CPU, higher PSNR
than LeRobot's AV1 and the same NSM perception error, at about twice the bytes
(``docs/BENCHMARKS.md``, "Video encodings"); any LeRobot reader decodes it (PyAV, torchcodec).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

__all__ = ["DEFAULT_VCODEC", "DEFAULT_VIDEO_ENCODING", "LEROBOT_CRF", "LEROBOT_VCODEC", "SOFTWARE_VCODECS",
           "VideoEncoding", "check_vcodec", "quiet_encoders", "video_encoding"]

LEROBOT_VCODEC = "libsvtav1"  # LeRobot 0.4.4's encoder for video features (AV1)
LEROBOT_CRF = 30  # encode_video_frames' default, which save_episode uses
SOFTWARE_VCODECS = ("h264", "hevc", "libsvtav1")  # LeRobot's software encoders (PyAV ships them)
X264_PRESETS = ("ultrafast", "superfast", "veryfast", "faster", "fast", "medium", "slow", "slower", "veryslow")
SVT_AV1_PRESETS = tuple(str(i) for i in range(14))  # SVT-AV1's 0 (slowest) to 13 (fastest)
CRF_RANGE = {"h264": (0, 51), "hevc": (0, 51), "libsvtav1": (1, 63)}  # the encoders' own ranges


@dataclass(frozen=True)
class VideoEncoding:
    """How a collection's camera streams are encoded: LeRobot's ``vcodec``, the crf, the
    encoder's speed preset (None: LeRobot's, SVT-AV1's 12 or the encoder's default)."""

    vcodec: str
    crf: int = LEROBOT_CRF
    preset: str | None = None

    @property
    def is_lerobots(self) -> bool:
        """Whether LeRobot's ``save_episode`` encodes exactly this (its crf and preset)."""
        return self.crf == LEROBOT_CRF and self.preset is None

    def codec_options(self, gop: int) -> dict[str, str]:
        """The encoder's options, as LeRobot's ``encode_video_frames`` builds them."""
        from lerobot.datasets.video_utils import _get_codec_options

        svt_preset = int(self.preset) if self.vcodec == "libsvtav1" and self.preset is not None else None
        options = _get_codec_options(self.vcodec, gop, self.crf, svt_preset)
        if self.preset is not None and self.vcodec != "libsvtav1":
            options["preset"] = self.preset
        return options

    def describe(self) -> str:
        preset = "LeRobot's preset" if self.preset is None else f"preset {self.preset}"
        return f"{self.vcodec}, crf {self.crf}, {preset}"


DEFAULT_VIDEO_ENCODING = VideoEncoding("h264", 18, "ultrafast")
DEFAULT_VCODEC = DEFAULT_VIDEO_ENCODING.vcodec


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


def check_crf(crf: object, vcodec: str) -> int:
    """``crf`` as an int in ``vcodec``'s range, else ``ValueError``."""
    low, high = CRF_RANGE.get(vcodec, (0, 51))
    if isinstance(crf, bool) or not isinstance(crf, int) or not low <= crf <= high:
        raise ValueError(f"crf must be an integer from {low} to {high} for {vcodec}, got {crf!r}")
    return crf


def check_preset(preset: object, vcodec: str) -> str:
    """``preset`` as the encoder's speed preset name, else ``ValueError``."""
    choices = {"h264": X264_PRESETS, "hevc": X264_PRESETS, "libsvtav1": SVT_AV1_PRESETS}.get(vcodec)
    if choices is None:
        raise ValueError(f"encoder presets are for the software encoders ({', '.join(SOFTWARE_VCODECS)}); "
                         f"{vcodec} takes none")
    text = str(preset) if isinstance(preset, int) and not isinstance(preset, bool) else preset
    if text not in choices:
        raise ValueError(f"encoder preset for {vcodec} must be one of {', '.join(choices)}, got {preset!r}")
    return text


def video_encoding(vcodec: str | None = None, crf: int | None = None, preset: str | int | None = None) -> VideoEncoding:
    """The encoding the options ask for, checked (``ValueError`` naming the valid choices).

    Without ``vcodec`` the options apply over :data:`DEFAULT_VIDEO_ENCODING`; with it, over
    LeRobot's encoding of that codec (crf 30, its preset), so ``vcodec="libsvtav1"`` alone is
    exactly what LeRobot writes."""
    base = DEFAULT_VIDEO_ENCODING if vcodec is None else VideoEncoding(check_vcodec(vcodec))
    return VideoEncoding(base.vcodec, base.crf if crf is None else check_crf(crf, base.vcodec),
                         base.preset if preset is None else check_preset(preset, base.vcodec))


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
