"""Frames and perception labels of a hanoi-env NSM collection (LeRobot v3.0 directory).

Read with pyarrow and PyAV directly rather than through ``lerobot``: nsm-agent must not
depend on hanoi-env, LeRobot pins an older torch, and decoding each episode's video once,
in order, is far faster than LeRobot's per-item seeking for a pass over every frame.
Layout (``hanoi_env/collect/writer.py``'s docstring): ``data/*/*.parquet`` rows with
``observation.state``, ``label.block_pos`` (3K,), ``label.block_present`` (K,),
``label.block_grasped`` (K,), K the scene's blocks (5 up to five blocks, else n); camera
frames either as lossless PNG images in the parquet rows (``image`` features: the nsm-50
default, what perception should train on, since the agent sees raw renders) or as
``videos/<key>/chunk-*/file-*.mp4`` located per episode by ``meta/episodes`` (``video``
features: lossy AV1, readable but a worse training source); the block catalogue in
``hanoi_collection.json``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["DatasetError", "EpisodeFrames", "NSMDataset"]

IMAGE_KEYS = {"agentview": "observation.images.image", "wrist": "observation.images.wrist_image"}
LABEL_KEYS = ("label.block_pos", "label.block_present", "label.block_grasped")


class DatasetError(ValueError):
    """The directory is not a hanoi-env collection with the NSM training labels."""


@dataclass
class EpisodeFrames:
    """One episode: images (T, H, W, 3) uint8 per camera, state (T, 8), labels per frame."""

    index: int
    agentview: np.ndarray
    wrist: np.ndarray
    state: np.ndarray
    block_pos: np.ndarray  # (T, K, 3)
    present: np.ndarray  # (T, K)
    grasped: np.ndarray  # (T, K)


class NSMDataset:
    """A hanoi-env ``nsm-*`` collection on disk, read episode by episode."""

    def __init__(self, root: str | Path):
        import pandas as pd
        import pyarrow.parquet as pq

        self.root = Path(root)
        manifest = self.root / "hanoi_collection.json"
        if not (self.root / "meta" / "info.json").exists():
            raise DatasetError(f"{self.root} is not a LeRobot dataset (no meta/info.json)")
        self.info = json.loads((self.root / "meta" / "info.json").read_text())
        missing = [k for k in LABEL_KEYS if k not in self.info.get("features", {})]
        if missing:
            raise DatasetError(
                f"{self.root} has no perception labels {missing}: collect it with an NSM preset "
                "(hanoi-env collect --preset nsm-50), which writes them"
            )
        self.storage = {}
        for key in IMAGE_KEYS.values():
            dtype = self.info["features"].get(key, {}).get("dtype")
            if dtype not in ("video", "image"):
                raise DatasetError(
                    f"{self.root}: camera stream {key} missing (dtype {dtype!r}; expected image or video)"
                )
            self.storage[key] = dtype
        self.manifest = json.loads(manifest.read_text()) if manifest.exists() else {}
        if "blocks" not in self.manifest:
            raise DatasetError(f"{manifest} lacks the block catalogue ('blocks'): re-collect with a newer hanoi-env")
        self.blocks = {int(b["id"]): b for b in self.manifest["blocks"]}
        self.episodes = pd.concat(
            [pq.read_table(f).to_pandas() for f in sorted((self.root / "meta" / "episodes").rglob("*.parquet"))]
        ).sort_values("episode_index").reset_index(drop=True)
        self._frames = pd.concat(
            [pq.read_table(f, columns=["episode_index", "frame_index", "observation.state", *LABEL_KEYS]).to_pandas()
             for f in sorted((self.root / "data").rglob("*.parquet"))]
        )

    def __len__(self) -> int:
        return len(self.episodes)

    def _video(self, ep, key: str) -> np.ndarray:
        import av

        chunk = int(ep[f"videos/{key}/chunk_index"])
        file = int(ep[f"videos/{key}/file_index"])
        path = self.root / self.info["video_path"].format(video_key=key, chunk_index=chunk, file_index=file)
        start, end = float(ep[f"videos/{key}/from_timestamp"]), float(ep[f"videos/{key}/to_timestamp"])
        frames = []
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            for frame in container.decode(stream):
                t = float(frame.pts * stream.time_base)
                if t < start - 1e-6:
                    continue
                if t >= end - 1e-6:
                    break
                frames.append(frame.to_ndarray(format="rgb24"))
        return np.stack(frames)

    def _images(self, ep, key: str) -> np.ndarray:
        import cv2
        import pyarrow.parquet as pq

        index = int(ep["episode_index"])
        path = self.root / self.info["data_path"].format(chunk_index=int(ep["data/chunk_index"]),
                                                          file_index=int(ep["data/file_index"]))
        table = pq.read_table(path, columns=["frame_index", key], filters=[("episode_index", "=", index)])
        order = np.argsort(table.column("frame_index").to_numpy())
        cells = table.column(key).to_pylist()
        out = []
        for cell in (cells[k] for k in order):
            img = cv2.imdecode(np.frombuffer(cell["bytes"], np.uint8), cv2.IMREAD_COLOR)
            out.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
        return np.stack(out)

    def episode(self, i: int) -> EpisodeFrames:
        """Decode episode ``i`` (both videos) with its per-frame labels."""
        ep = self.episodes.iloc[i]
        rows = self._frames[self._frames["episode_index"] == int(ep["episode_index"])].sort_values("frame_index")
        n = len(rows)
        views = {name: self._video(ep, key) if self.storage[key] == "video" else self._images(ep, key)
                 for name, key in IMAGE_KEYS.items()}
        for name, v in views.items():
            if len(v) < n:
                raise DatasetError(f"episode {i}: {name} video holds {len(v)} frames for {n} rows")
        return EpisodeFrames(
            index=int(ep["episode_index"]),
            agentview=views["agentview"][:n],
            wrist=views["wrist"][:n],
            state=np.stack(rows["observation.state"].to_numpy()).astype(np.float64),
            block_pos=np.stack(rows["label.block_pos"].to_numpy()).reshape(n, -1, 3).astype(np.float64),
            present=np.stack(rows["label.block_present"].to_numpy()).astype(bool),
            grasped=np.stack(rows["label.block_grasped"].to_numpy()).astype(bool),
        )
