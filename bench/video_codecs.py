"""Video encodings for collected camera frames: cost, size and what the lossy frames do.

Takes lossless frames with ground-truth block positions (an NSM collection's PNG frames,
``hanoi-env collect --preset nsm-100``), encodes each episode's two camera streams with
each encoding as a video collection does (``hanoi_env.collect.video.encode_video``: for
LeRobot's own encodings, a codec alone, the bytes of LeRobot's ``encode_video_frames`` at
crf 30, GOP 2, yuv420p, as the collection tests check), decodes them with PyAV (what
LeRobot's ``pyav`` backend and ``hanoi-env show`` use), and reports per encoding:

- encoding and decoding CPU milliseconds per frame and camera (one encoder thread, this
  process), and the bytes per frame;
- the decoded frames against the lossless ones: PSNR, and the mean absolute difference;
- the shipped NSM perception (``nsm_agent``'s default model, trained on lossless frames)
  run on the decoded frames: its 3-D block-position error against the labels, beside its
  error on the lossless frames themselves (the agent sees raw renders at run time, so a
  codec that moves this error is one the NSM perception data cannot use).

    python bench/video_codecs.py --dataset data/nsm-100 --episodes 6 --write

An encoding is ``CODEC[:CRF[:PRESET]]`` (``--encodings``), e.g. ``h264:18:ultrafast``, the
collection's default; a codec alone is LeRobot's encoding of it.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
from _benchmarks_md import append_to_benchmarks  # bench/ is on sys.path when run as a script
from _nsm_data import nsm_collection_missing

ENCODINGS = ("libsvtav1", "h264", "hevc", "h264:18:ultrafast", "h264:20:veryfast")


def parse_encoding(text: str):
    """``CODEC[:CRF[:PRESET]]`` as a checked VideoEncoding (a codec alone: LeRobot's)."""
    from hanoi_env.collect.codecs import video_encoding

    codec, _, rest = text.partition(":")
    crf, _, preset = rest.partition(":")
    return video_encoding(codec, int(crf) if crf else None, preset or None)


def _encode_decode(frames: np.ndarray, encoding, work: Path) -> tuple[np.ndarray, float, float, int]:
    """``frames`` through the collection's encoder and back: decoded frames, encoding and
    decoding CPU seconds, bytes."""
    import av

    from hanoi_env.collect.video import encode_video

    out = work / "video.mp4"
    cpu = time.process_time()
    encode_video(list(frames), out, 20, encoding, encoder_threads=1)
    cpu = time.process_time() - cpu
    dec = time.process_time()
    with av.open(str(out)) as container:
        container.streams.video[0].thread_count = 1
        decoded = np.stack([f.to_ndarray(format="rgb24") for f in container.decode(video=0)])
    dec = time.process_time() - dec
    return decoded, cpu, dec, out.stat().st_size


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


def _perception_errors(model, ep, agentview: np.ndarray, wrist: np.ndarray, blocks: dict) -> list[float]:
    """Millimetres between perceived and labelled centres, every present block the cameras see."""
    ids = [b for b in range(1, 6) if ep.present[0, b - 1]]
    errors = []
    for t in range(len(ep.state)):
        seen = model.perceive(agentview[t], wrist[t], ep.state[t], [blocks[b] for b in ids])
        for b in ids:
            if seen[b].found:
                errors.append(1000 * float(np.linalg.norm(seen[b].position - ep.block_pos[t, b - 1])))
    return errors


def main() -> None:
    from tqdm import tqdm

    from nsm_agent.model import default_model_dir
    from nsm_agent.perception import BlockPerception, NSMDataset

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", type=Path, default=Path("data/nsm-100"),
                   help="an NSM collection with PNG (lossless) frames and labels")
    p.add_argument("--episodes", type=int, default=6, help="its first episodes to encode")
    p.add_argument("--encodings", default=",".join(ENCODINGS),
                   help="comma-separated CODEC[:CRF[:PRESET]] (a codec alone: LeRobot's encoding of it)")
    p.add_argument("--write", action="store_true", help="append the table to docs/BENCHMARKS.md")
    args = p.parse_args()
    try:
        encodings = {text: parse_encoding(text) for text in args.encodings.split(",") if text}
    except ValueError as e:
        p.error(str(e))
    from hanoi_env.collect.codecs import quiet_encoders

    quiet_encoders()
    if nsm_collection_missing(args.dataset):
        return
    ds = NSMDataset(args.dataset)
    if any(kind != "image" for kind in ds.storage.values()):
        p.error(f"{args.dataset} stores video: the comparison needs lossless (PNG) frames")
    model = BlockPerception.load(default_model_dir() / "perception")

    rows = {name: {"cpu": 0.0, "dec": 0.0, "bytes": 0, "psnr": [], "mad": [], "err": []}
            for name in ("lossless", *encodings)}
    frames_n = 0
    with tempfile.TemporaryDirectory(prefix="video-codecs-") as tmp:
        for i in tqdm(range(min(args.episodes, len(ds))), desc="encode + perceive", unit="ep"):
            ep = ds.episode(i)
            frames_n += len(ep.state)
            rows["lossless"]["err"] += _perception_errors(model, ep, ep.agentview, ep.wrist, ds.blocks)
            for codec, encoding in encodings.items():
                views = []
                for raw in (ep.agentview, ep.wrist):
                    decoded, cpu, dec, size = _encode_decode(raw, encoding, Path(tmp))
                    if decoded.shape != raw.shape:
                        raise RuntimeError(f"{codec}: {decoded.shape[0]} frames decoded of {raw.shape[0]}")
                    r = rows[codec]
                    r["cpu"] += cpu
                    r["dec"] += dec
                    r["bytes"] += size
                    r["psnr"].append(_psnr(decoded, raw))
                    r["mad"].append(float(np.mean(np.abs(decoded.astype(np.int16) - raw.astype(np.int16)))))
                    views.append(decoded)
                rows[codec]["err"] += _perception_errors(model, ep, views[0], views[1], ds.blocks)

    lines = [
        f"### Video encodings for camera frames ({dt.date.today().isoformat()})",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, no GPU. Command: `python bench/video_codecs.py "
        f"--dataset {args.dataset} --episodes {args.episodes} --encodings {args.encodings}`. {frames_n} frames "
        f"of {args.episodes} episodes, both cameras 256x256, encoded as a collection encodes them (GOP 2, "
        "yuv420p, one encoder thread; a codec alone is LeRobot's encoding: crf 30, its preset) and decoded "
        "with PyAV (one thread); perception error of the shipped NSM model against the labels (every block "
        "a camera sees, every frame).",
        "",
        "| frames | encoding | encode CPU ms per frame per camera | decode CPU ms | KB per frame per camera "
        "| PSNR dB (mean) | mean abs. difference (0-255) | perception error mm: median | p95 | max |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in rows.items():
        err = np.array(r["err"])
        per = 2 * frames_n
        cost = "-" if name == "lossless" else f"{1000 * r['cpu'] / per:.2f}"
        dec = "-" if name == "lossless" else f"{1000 * r['dec'] / per:.2f}"
        described = "-" if name == "lossless" else encodings[name].describe()
        size = "-" if name == "lossless" else f"{r['bytes'] / per / 1024:.2f}"
        psnr = "-" if name == "lossless" else f"{np.mean(r['psnr']):.1f}"
        mad = "-" if name == "lossless" else f"{np.mean(r['mad']):.2f}"
        lines.append(f"| {name} | {described} | {cost} | {dec} | {size} | {psnr} | {mad} | {np.median(err):.2f} | "
                     f"{np.percentile(err, 95):.2f} | {err.max():.1f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.write:
        append_to_benchmarks(text)


if __name__ == "__main__":
    main()
