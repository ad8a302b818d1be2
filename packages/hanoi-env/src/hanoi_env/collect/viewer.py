"""Look at a collected dataset: a video of one episode, and summary statistics."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np

__all__ = ["format_stats", "load", "show", "stats"]


def load(root: Path):
    """Open a dataset written by ``hanoi-env collect`` (root = the output directory).

    A collection of another format version than this hanoi-env's is refused
    (:func:`hanoi_env.collect.runner.read_manifest`); a bare LeRobot dataset (no
    ``hanoi_collection.json``) is opened as it is.
    """
    from hanoi_env.collect.runner import read_manifest

    root = Path(root)
    if not (root / "meta" / "info.json").exists():
        raise ValueError(f"{root} is not a LeRobot dataset (no meta/info.json)")
    manifest = read_manifest(root)
    try:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
    except ImportError as e:
        raise ValueError(f"reading a dataset needs lerobot ({e}): pip install 'hanoi-env[datasets]' and then "
                         "pip install --no-deps lerobot==0.4.4 (docs/DEPENDENCIES.md says why --no-deps)") from e

    repo_id = f"hanoi-env/{manifest['preset']}" if manifest else root.name
    # pyav decodes everywhere; torchcodec (not installed by hanoi-env[datasets], LeRobot's
    # default where it is) needs system FFmpeg libraries.
    try:
        return LeRobotDataset(repo_id, root=root, video_backend="pyav")
    except Exception as e:  # datasets' and pyarrow's errors have no common base: name the dataset
        detail = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ValueError(f"{root}: LeRobot cannot read this dataset ({type(e).__name__}: {detail}); "
                         "a file may be truncated (an interrupted copy?): collect it again, or --resume "
                         "the collection") from e


def _to_uint8(img) -> np.ndarray:
    a = img.numpy() if hasattr(img, "numpy") else np.asarray(img)
    if a.shape[0] == 3:  # CHW float in [0, 1]
        a = np.transpose(a, (1, 2, 0))
    if a.dtype != np.uint8:
        a = np.clip(a * 255.0, 0, 255).astype(np.uint8)
    return a


def show(root: Path, episode: int, out: Path | None = None) -> Path:
    """Write ``episode``'s two camera streams side by side with the command text, as MP4."""
    import cv2

    out = video_path(root, episode, out)  # before the dataset loads: a bad --out fails at once
    ds = load(root)
    n = ds.meta.total_episodes
    if not 0 <= episode < n:
        raise ValueError(f"episode {episode} does not exist; the dataset has episodes 0..{n - 1}")
    ep = ds.meta.episodes[episode]
    start, end = int(ep["dataset_from_index"]), int(ep["dataset_to_index"])
    writer = None
    for i in range(start, end):
        item = ds[i]
        frame = np.concatenate([_to_uint8(item["observation.images.image"]),
                                _to_uint8(item["observation.images.wrist_image"])], axis=1).copy()
        cv2.putText(frame, str(item["task"]), (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
        if writer is None:
            writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), int(ds.fps),
                                     (frame.shape[1], frame.shape[0]))
            if not writer.isOpened():
                raise ValueError(f"OpenCV cannot write an MP4 video to {out}")
        writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    if writer is not None:
        writer.release()
    if not out.is_file() or out.stat().st_size == 0:
        raise ValueError(f"no video was written to {out}")
    return out


def video_path(root: Path, episode: int, out: Path | None) -> Path:
    """Where ``show`` writes: ``out`` (a ``.mp4`` file, or a folder to write
    ``episode_NNNN.mp4`` into), by default into the dataset folder; ``ValueError`` when
    it cannot be written there."""
    import os

    name = f"episode_{episode:04d}.mp4"
    out = Path(root) / name if out is None else Path(out)
    if out.is_dir():
        out = out / name
    elif out.suffix.lower() != ".mp4":
        raise ValueError(f"--out {out}: give a .mp4 file or an existing folder")
    if not out.parent.is_dir():
        raise ValueError(f"--out {out}: the folder {out.parent} does not exist")
    if not os.access(out.parent, os.W_OK) or (out.exists() and not os.access(out, os.W_OK)):
        raise ValueError(f"--out {out}: not writable")
    return out


def stats(root: Path) -> dict:
    """Episodes, frames, tasks, and the collection's success/failure counts."""
    ds = load(root)
    tasks = Counter(int(x) for x in ds.hf_dataset["task_index"])
    names = {int(i): t for t, i in zip(ds.meta.tasks.index, ds.meta.tasks["task_index"], strict=True)}
    out = {
        "episodes": int(ds.meta.total_episodes),
        "frames": int(ds.meta.total_frames),
        "fps": int(ds.fps),
        "tasks": {names.get(int(k), str(k)): int(v) for k, v in sorted(tasks.items(), key=lambda kv: -kv[1])},
    }
    rec_path = Path(root) / "hanoi_episodes.jsonl"
    if rec_path.exists():
        recs = [json.loads(x) for x in rec_path.read_text().splitlines() if x.strip()]
        out["successful_episodes"] = sum(r["success"] for r in recs)
    manifest = Path(root) / "hanoi_collection.json"
    if manifest.exists():  # load() checked it
        out["collection"] = json.loads(manifest.read_text())
    return out


def format_stats(s: dict) -> str:
    lines = [f"episodes: {s['episodes']}", f"frames: {s['frames']} at {s['fps']} fps"]
    if "successful_episodes" in s:
        lines.append(f"successful expert episodes saved: {s['successful_episodes']} (failed ones are never written)")
    lines.append(f"tasks ({len(s['tasks'])}):")
    lines += [f"  {n:7d}  {t}" for t, n in s["tasks"].items()]
    return "\n".join(lines)
