"""``hanoi-env``: collect demonstrations, view and summarise datasets.

    hanoi-env collect --preset nsm-50 --out data/nsm-50   # --workers N: N simulating processes
    hanoi-env collect --preset vla-300 --prompt "Play Towers of Hanoi" --out data/vla-300-e2e
    hanoi-env show data/nsm-50 --episode 3          # MP4 of both cameras with the command
    hanoi-env stats data/nsm-50

Bad arguments print one line and exit with code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hanoi_env.argtypes import int_at_least
from hanoi_env.headless import configure_headless_gl

configure_headless_gl()


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit code 2
        self.exit(2, f"hanoi-env: error: {message}\n")


def _vcodec(text: str) -> str:
    """``--vcodec``: checked while parsing (one line, before the simulator is imported)."""
    try:
        from hanoi_env.collect.codecs import check_vcodec

        return check_vcodec(text)
    except ImportError:  # no lerobot: collect() says how to install it
        return text
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _camera_size(text: str) -> int:
    """``--camera-size``: an integer in the env's bounds, checked while parsing."""
    from hanoi_env.collect.runner import (  # light: no simulator, no LeRobot
        CollectionError,
        check_camera_size,
    )

    try:
        value: object = int(text)
    except ValueError:
        value = text  # named as given in check_camera_size's error
    try:
        return check_camera_size(value)
    except CollectionError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def build_parser() -> argparse.ArgumentParser:
    from hanoi_env.collect.presets import PRESETS

    p = _Parser(prog="hanoi-env", description="Hanoi demonstrations in LeRobot format.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    c = sub.add_parser("collect", help="collect expert demonstrations into a LeRobot dataset")
    c.add_argument("--preset", required=True, choices=sorted(PRESETS))
    c.add_argument("--out", required=True, type=Path)
    c.add_argument("--episodes", type=int_at_least(1), default=None, help="override the preset's size")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--n-blocks", type=int_at_least(1), default=3)
    c.add_argument("--prompt", default=None, help='one prompt for every frame, e.g. "Play Towers of Hanoi"')
    c.add_argument("--video", action=argparse.BooleanOptionalAction, default=None,
                   help="encode camera streams as video (--vcodec) or store lossless PNG frames in parquet "
                        "(default: the preset's, video for vla-300, PNG for nsm-50)")
    c.add_argument("--workers", type=int_at_least(1), default=None,
                   help="processes simulating episodes in parallel (default: this machine's CPUs); the dataset "
                        "is the same, byte for byte, for any number")
    c.add_argument("--png-level", type=int, choices=range(10), default=None, metavar="0-9",
                   help="zlib level of the PNG frames (image features; the pixels are the same at every level): "
                        "default 1, or the level a resumed collection was started at; LeRobot's own is 6")
    c.add_argument("--vcodec", type=_vcodec, default=None, metavar="CODEC",
                   help="LeRobot's encoder of video features: h264, hevc, libsvtav1 (AV1, LeRobot's default) or "
                        "a hardware one LeRobot names. Default: h264 at crf 18 with the ultrafast preset (a tenth "
                        "of AV1's encoding time, the same NSM perception error, twice the bytes); a codec given "
                        "alone is encoded as LeRobot encodes it (crf 30, its preset). A resumed collection keeps "
                        "the encoding it was started with")
    c.add_argument("--crf", type=int, default=None, metavar="N",
                   help="the video encoder's constant rate factor (lower: better and larger; h264/hevc 0-51, "
                        "libsvtav1 1-63); default 18 for the default h264, LeRobot's 30 with --vcodec")
    c.add_argument("--encoder-preset", default=None, metavar="NAME",
                   help="the video encoder's speed preset: x264/x265's ultrafast ... veryslow, or SVT-AV1's 0-13; "
                        "default ultrafast for the default h264, LeRobot's with --vcodec")
    c.add_argument("--camera-size", type=_camera_size, default=None, metavar="PIXELS",
                   help="side of both cameras' square frames (default 256, the benchmark protocol's, or the size a "
                        "resumed collection was started at); a policy trained on them runs with `hanoi-bench run "
                        "--camera-size` of the same size")
    g = c.add_mutually_exclusive_group()
    g.add_argument("--resume", action="store_true", help="continue an interrupted collection")
    g.add_argument("--overwrite", action="store_true", help="delete an existing output directory first")
    s = sub.add_parser("show", help="write an MP4 of one episode's two camera streams with the command text")
    s.add_argument("dataset", type=Path)
    s.add_argument("--episode", type=int, default=0)
    s.add_argument("--out", type=Path, default=None)
    t = sub.add_parser("stats", help="episodes, frames, tasks and success counts of a dataset")
    t.add_argument("dataset", type=Path)
    return p


def _check_video_encoding(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """A new collection's ``--vcodec/--crf/--encoder-preset`` checked together, before the
    simulator is imported (a resumed one is checked against what it started with)."""
    if args.command != "collect" or args.resume or (args.crf is None and args.encoder_preset is None):
        return
    try:
        from hanoi_env.collect.codecs import video_encoding

        video_encoding(args.vcodec, args.crf, args.encoder_preset)
    except ImportError:  # no lerobot: collect() says how to install it
        return
    except ValueError as e:
        parser.error(str(e))


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _check_video_encoding(parser, args)
    try:
        if args.command == "collect":
            from hanoi_env.collect.parallel import WorkerError
            from hanoi_env.collect.runner import (
                CollectionError,
                as_jsonable,
                collect,
                default_workers,
            )
            from hanoi_env.task import BLOCKS

            if args.n_blocks > len(BLOCKS):
                raise CollectionError(f"--n-blocks must be from 1 to {len(BLOCKS)}, got {args.n_blocks}")
            try:
                workers = default_workers() if args.workers is None else args.workers
                summary = collect(args.out, args.preset, args.episodes, args.seed, args.n_blocks, args.prompt,
                                  args.video, args.resume, args.overwrite, workers=workers,
                                  png_level=args.png_level, vcodec=args.vcodec,
                                  camera_size=args.camera_size, crf=args.crf,
                                  encoder_preset=args.encoder_preset)
            except KeyboardInterrupt:
                print("interrupted: every completed episode is saved; continue with --resume", file=sys.stderr)
                return 130
            except WorkerError as e:  # not bad input: a worker process died
                print(f"hanoi-env: error: {e}", file=sys.stderr)
                return 1
            print(json.dumps(as_jsonable(summary)))
            return 0
        from hanoi_env.collect import viewer

        if args.command == "show":
            path = viewer.show(args.dataset, args.episode, args.out)
            print(f"wrote {path}")
            return 0
        print(viewer.format_stats(viewer.stats(args.dataset)))
        return 0
    except ValueError as e:  # CollectionError and bad dataset paths
        print(f"hanoi-env: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
