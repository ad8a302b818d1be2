"""LeRobotDataset v3.0 writing through lerobot's own API, crash-safe per episode.

Features of collection format version 3 (``hanoi_collection.json``'s ``"version"``; one
row per control step, fps = the control frequency, 20):

| key | dtype | shape | meaning |
|---|---|---|---|
| ``observation.images.image`` | video or image | (256, 256, 3) | agentview camera, upright |
| ``observation.images.wrist_image`` | video or image | (256, 256, 3) | wrist camera, upright |
| ``observation.state`` | float32 | (8,) | eef position, eef axis-angle, 2 finger joints (below) |
| ``action`` | float32 | (7,) | OSC_POSE delta + gripper, as sent to the env |
| ``subtask_index`` | int64 | (1,) | 0-based sub-task (pick, place, ...) of the expert's plan |
| ``move_index`` | int64 | (1,) | 0-based move of the plan |
| ``observation.symbolic_state`` | int64 | (K,) | per block 1..K: ``area * 8 + height`` or -1 (``state_vector``) |
| ``task`` | string | | the current sub-task command, or the single end-to-end prompt |

Presets with training labels (``nsm-50``, ``nsm-100``) add ground truth for perception, one row per
frame, taken from the simulator at the frame's observation. They are labels for training
and evaluation, never observations: agents must not read them at run time (they are not
``observation.*`` keys, and the environment's ``rgb`` mode has no such data).

| key | dtype | shape | meaning |
|---|---|---|---|
| ``label.block_pos`` | float32 | (3K,) | per block 1..K: centre x, y, z (world frame, m); zeros if absent |
| ``label.block_present`` | int64 | (K,) | per block id 1..K: 1 if the block is in the scene |
| ``label.block_grasped`` | int64 | (K,) | per block 1..K: 1 if both finger pads touch it (detector's ``grasped``) |

K is 5 for collections of up to five blocks and ``n_blocks`` for 6 or 7 (the blocks of the
scene: :func:`hanoi_env.task.model_block_count`).

Sub-step boundaries for skills come from the demonstration itself: ``subtask_index``
(pick, place) and the changes of the gripper command ``action[6]``.

``observation.state`` is the environment's ``state`` observation: ``[0:3]`` robosuite's
``robot0_eef_pos`` (the grip site, world frame, metres); ``[3:6]`` robosuite's
``robot0_eef_quat`` (the hand body) through robosuite's ``quat2axisangle`` with no sign
flip (axis times angle, angle in [0, 2 pi], continuous around the working pose, about
(3.14, 0, 0.2) at the start: the encoding of the paper's runner and openpi's LIBERO
example); ``[6:8]`` the two finger joint positions. Version 1 datasets had the grip site's
orientation with the quaternion flipped to ``w >= 0`` (angle in [0, pi]) and the previous
dynamics; they are not to be mixed with version 2 (``--resume`` refuses; see
``hanoi_env.collect.runner``).

Image features are PNG files at zlib level ``png_level`` (default ``DEFAULT_PNG_LEVEL``, 1;
LeRobot's ``add_frame`` writes 6): lossless at every level, so the pixels are the same and
only the files' bytes and sizes differ. Episode statistics of camera frames come from
:mod:`hanoi_env.collect.frame_stats` (LeRobot's values, bit for bit, faster). Video
features are encoded by LeRobot with ``vcodec`` (None: LeRobot's own AV1) at LeRobot's crf
and preset, or arrive as MP4s encoded where the frames were made (a parallel worker, or the
serial collection for an encoding LeRobot cannot make: :mod:`hanoi_env.collect.video`).

Crash safety: after every episode the writers are closed (``finalize``) and the dataset
is reopened for appending, the way ``lerobot-record --resume`` does it (from the metadata
only: :meth:`DatasetWriter._open`). A kill therefore
loses at most the episode in progress. A kill inside a save (LeRobot writes
``meta/info.json`` before it closes the episode's data and metadata files) would leave a
dataset that does not load, so each save first takes a checkpoint (``ROOT/.hanoi_checkpoint``:
copies of ``meta/info.json``, ``stats.json``, ``tasks.parquet`` and the list of episode
files), dropped once the save is complete and recorded; reopening for ``--resume`` rolls an interrupted
save back to it (:func:`roll_back_interrupted_save`). Each reopen makes Hugging Face ``datasets`` cache an
Arrow copy of every row so far (images included), which would grow the user's cache
quadratically (38 GB for one PNG nsm-50); the writer points ``datasets`` at a private
temporary cache and keeps only the latest copy.
"""

from __future__ import annotations

import functools
import io
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from unittest import mock

import numpy as np

from hanoi_env.collect.codecs import DEFAULT_VCODEC, LEROBOT_VCODEC, check_vcodec, quiet_encoders
from hanoi_env.collect.speedups import Speedups
from hanoi_env.spec import AGENTVIEW, CONTROL_FREQ, WRIST
from hanoi_env.task import BASE_MODEL_BLOCKS

__all__ = ["BLOCK_ROWS", "DEFAULT_PNG_LEVEL", "DEFAULT_VCODEC", "IMAGE_KEYS", "LEROBOT_PNG_LEVEL",
           "LEROBOT_VCODEC", "DatasetWriter", "EncodedImage", "EpisodeVideo", "FrameInVideo", "Speedups", "build_frame",
           "check_png_level", "check_vcodec", "dataset_features", "encode_png", "label_features", "png_compress_level"]

BLOCK_ROWS = BASE_MODEL_BLOCKS  # K of collections of up to five blocks
ROBOT_TYPE = "panda"
IMAGE_KEYS = ("observation.images.image", "observation.images.wrist_image")


def label_features(block_rows: int = BLOCK_ROWS) -> dict:
    """The ``label.*`` features of a collection whose scenes hold blocks 1..``block_rows``."""
    ids = range(1, block_rows + 1)
    return {
        "label.block_pos": {"dtype": "float32", "shape": (3 * block_rows,),
                            "names": [f"block{i}_{ax}" for i in ids for ax in "xyz"]},
        "label.block_present": {"dtype": "int64", "shape": (block_rows,), "names": [f"block{i}" for i in ids]},
        "label.block_grasped": {"dtype": "int64", "shape": (block_rows,), "names": [f"block{i}" for i in ids]},
    }


def dataset_features(image_size: int = 256, video: bool = True, labels: bool = False,
                     block_rows: int = BLOCK_ROWS) -> dict:
    """The dataset's feature dict (with the ``label.*`` training labels when ``labels``);
    ``block_rows``: K, the blocks of its scenes (module docstring)."""
    img = {"dtype": "video" if video else "image", "shape": (image_size, image_size, 3),
           "names": ["height", "width", "channels"]}
    features = {
        "observation.images.image": dict(img),
        "observation.images.wrist_image": dict(img),
        "observation.state": {"dtype": "float32", "shape": (8,),
                              "names": ["eef_x", "eef_y", "eef_z", "eef_ax", "eef_ay", "eef_az",
                                        "finger_l", "finger_r"]},
        "action": {"dtype": "float32", "shape": (7,),
                   "names": ["dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper"]},
        "subtask_index": {"dtype": "int64", "shape": (1,), "names": None},
        "move_index": {"dtype": "int64", "shape": (1,), "names": None},
        "observation.symbolic_state": {"dtype": "int64", "shape": (block_rows,),
                                       "names": [f"block{i}" for i in range(1, block_rows + 1)]},
    }
    if labels:
        features.update(label_features(block_rows))
    return features


def build_frame(obs: Mapping[str, np.ndarray], action: np.ndarray, task: str, subtask_index: int,
                move_index: int, symbolic_state: list[int], grasped: frozenset[int] | set[int] = frozenset(),
                labels: bool = False) -> dict:
    """One dataset row: ``obs`` is a state-mode observation with both images (its privileged
    block poses become the ``label.*`` columns when ``labels``, one row per block of the scene)."""
    frame = {
        "observation.images.image": obs[AGENTVIEW],
        "observation.images.wrist_image": obs[WRIST],
        "observation.state": np.asarray(obs["state"], dtype=np.float32),
        "action": np.asarray(action, dtype=np.float32),
        "subtask_index": np.array([subtask_index], dtype=np.int64),
        "move_index": np.array([move_index], dtype=np.int64),
        "observation.symbolic_state": np.asarray(symbolic_state, dtype=np.int64),
        "task": task,
    }
    if labels:
        rows = len(obs["blocks_present"])
        frame["label.block_pos"] = np.asarray(obs["block_pos"], dtype=np.float32).reshape(3 * rows)
        frame["label.block_present"] = np.asarray(obs["blocks_present"], dtype=np.int64)
        frame["label.block_grasped"] = np.array([int(b in grasped) for b in range(1, rows + 1)], dtype=np.int64)
    return frame


LEROBOT_PNG_LEVEL = 6  # LeRobot 0.4.4's add_frame level for image features (1 for video's temporary frames)
DEFAULT_PNG_LEVEL = 1  # this collection's level for image features (lossless; module docstring)


def png_compress_level(video: bool, png_level: int | None = None) -> int:
    """The PNG compress level frames are written at: 1 for the temporary frames of video
    features (LeRobot's, whatever ``png_level`` says), else ``png_level``, or LeRobot's 6."""
    if video:
        return 1
    return LEROBOT_PNG_LEVEL if png_level is None else check_png_level(png_level)


def check_png_level(png_level: object) -> int:
    """``png_level`` as an int from 0 to 9 (zlib's levels), else ``ValueError``."""
    if isinstance(png_level, bool) or not isinstance(png_level, int) or not 0 <= png_level <= 9:
        raise ValueError(f"png_level must be an integer from 0 to 9 (zlib's levels), got {png_level!r}")
    return png_level


def encode_png(image: np.ndarray, compress_level: int) -> bytes:
    """``image`` (HxWx3 uint8) as the PNG bytes LeRobot's ``write_image`` makes of it (PIL)."""
    import PIL.Image

    buf = io.BytesIO()
    PIL.Image.fromarray(image).save(buf, format="PNG", compress_level=compress_level)
    return buf.getvalue()


class EncodedImage(np.ndarray):
    """A frame already encoded (``png``, at ``compress_level``), for ``add_built_frame``.

    It has the frame's shape (so it passes LeRobot's checks) but no pixels (a broadcast
    zero); the writer stores its bytes where LeRobot would encode the pixels, so a frame
    encoded in a worker process costs the writer nothing but the file write.
    """

    png: bytes
    compress_level: int

    @classmethod
    def of(cls, png: bytes, compress_level: int, shape: tuple[int, ...]) -> EncodedImage:
        image = np.broadcast_to(np.zeros((), np.uint8), shape).view(cls)
        image.png, image.compress_level = png, compress_level
        return image


class FrameInVideo(np.ndarray):
    """A video feature's frame that is already in an MP4 the episode's worker encoded
    (:mod:`hanoi_env.collect.video`): the frame's shape for LeRobot's checks, no pixels,
    and no temporary PNG file; the MP4 and its statistics come with ``save_episode``."""

    @classmethod
    def of(cls, shape: tuple[int, ...]) -> FrameInVideo:
        return np.broadcast_to(np.zeros((), np.uint8), shape).view(cls)


@dataclass(frozen=True)
class EpisodeVideo:
    """One camera's MP4 of the episode being saved, and its entry in the episode statistics."""

    mp4: bytes
    stats: dict[str, np.ndarray]


CHECKPOINT = ".hanoi_checkpoint"
CHECKPOINTED = ("meta/info.json", "meta/stats.json", "meta/tasks.parquet")  # what LeRobot rewrites in a save
EPISODE_DIRS = ("data", "meta/episodes", "videos")  # where a save adds files


def _episode_files(root: Path) -> dict[str, list[int]]:
    """Every file a save may add or change: relative path -> [size, mtime in ns]."""
    files = {}
    for folder in EPISODE_DIRS:
        for path in sorted((root / folder).rglob("*")):
            if path.is_file():
                st = path.stat()
                files[str(path.relative_to(root))] = [st.st_size, st.st_mtime_ns]
    return files


def _remove_dir(path: Path) -> None:
    """Remove a folder: renamed first, so a kill never leaves it half deleted under its name."""
    if path.exists():
        gone = path.with_name(path.name + ".old")
        shutil.rmtree(gone, ignore_errors=True)
        os.replace(path, gone)
        shutil.rmtree(gone, ignore_errors=True)


def take_checkpoint(root: Path) -> None:
    """Before a save: copies of the metadata LeRobot rewrites and the list of episode files."""
    root = Path(root)
    tmp = root / (CHECKPOINT + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    for rel in CHECKPOINTED:
        if (root / rel).exists():
            shutil.copy2(root / rel, tmp / rel.replace("/", "__"))
    absent = [rel for rel in CHECKPOINTED if not (root / rel).exists()]
    (tmp / "files.json").write_text(json.dumps({"files": _episode_files(root), "absent": absent}))
    _remove_dir(root / CHECKPOINT)
    os.replace(tmp, root / CHECKPOINT)


def drop_checkpoint(root: Path) -> None:
    """After a complete save."""
    _remove_dir(Path(root) / CHECKPOINT)


def roll_back_interrupted_save(root: Path) -> bool:
    """Undo a save a kill interrupted (a checkpoint is still there); True if there was one.

    The checkpointed metadata is put back and every episode file the save added is
    deleted, so the dataset holds the episodes it held before that save. A file the save
    changed in place cannot be restored: that raises ``ValueError``.
    """
    root = Path(root)
    shutil.rmtree(root / (CHECKPOINT + ".tmp"), ignore_errors=True)
    shutil.rmtree(root / (CHECKPOINT + ".old"), ignore_errors=True)
    checkpoint = root / CHECKPOINT
    if not checkpoint.exists():
        return False
    before = json.loads((checkpoint / "files.json").read_text())
    now = _episode_files(root)
    changed = [f for f, stat in before["files"].items() if now.get(f) != stat]
    if changed:
        raise ValueError(f"{root}: an interrupted save changed {changed[0]} in place; it cannot be rolled back "
                         "(collect again with --overwrite)")
    for rel in set(now) - set(before["files"]):
        (root / rel).unlink()
    for rel in CHECKPOINTED:
        copy = checkpoint / rel.replace("/", "__")
        if copy.exists():
            shutil.copy2(copy, root / (rel + ".tmp"))
            os.replace(root / (rel + ".tmp"), root / rel)
        elif rel in before["absent"]:
            (root / rel).unlink(missing_ok=True)
    drop_checkpoint(root)
    return True


def episodes_on_disk(root: Path) -> int:
    """The episodes the LeRobot dataset at ``root`` holds, after rolling back an interrupted
    save (0 without a dataset)."""
    roll_back_interrupted_save(root)
    info = Path(root) / "meta" / "info.json"
    return int(json.loads(info.read_text()).get("total_episodes", 0)) if info.exists() else 0


class DatasetWriter:
    """Creates or reopens a LeRobot dataset and appends whole episodes."""

    def __init__(self, root: Path, repo_id: str, image_size: int = 256, video: bool = True, resume: bool = False,
                 labels: bool = False, png_level: int | None = None, speedups: Speedups | None = None,
                 vcodec: str | None = None, block_rows: int = BLOCK_ROWS):
        try:
            from lerobot.datasets.lerobot_dataset import LeRobotDataset
        except ImportError as e:
            raise ImportError(
                f"dataset collection needs lerobot ({e}): pip install 'hanoi-env[datasets]' and then "
                "pip install --no-deps lerobot==0.4.4 (docs/DEPENDENCIES.md says why --no-deps)"
            ) from e

        self._cls = LeRobotDataset
        self.root = Path(root)
        self.repo_id = repo_id
        self.video = video
        self.labels = labels
        self.png_level = png_compress_level(video, png_level)
        # LeRobot's encoder for video features (None: LeRobot's own), passed on every (re)open
        self.vcodec = check_vcodec(LEROBOT_VCODEC if vcodec is None else vcodec)
        if video:
            quiet_encoders()
        self.speedups = Speedups() if speedups is None else speedups
        self._hf_cache = Path(tempfile.mkdtemp(prefix="hanoi-collect-hf-cache-"))
        self._generation = 0
        self._use_cache(0)
        if resume:
            roll_back_interrupted_save(self.root)
            self.dataset = self._open()
        else:
            self.dataset = LeRobotDataset.create(
                repo_id=repo_id,
                fps=CONTROL_FREQ,
                features=dataset_features(image_size, video, labels, block_rows),
                root=self.root,
                robot_type=ROBOT_TYPE,
                use_videos=video,
                image_writer_threads=0,
                vcodec=self.vcodec,
            )
        self._accept_encoded_images()

    @property
    def num_episodes(self) -> int:
        return int(self.dataset.meta.total_episodes)

    def add_frame(self, obs: Mapping[str, np.ndarray], action: np.ndarray, task: str,
                  subtask_index: int, move_index: int, symbolic_state: list[int],
                  grasped: frozenset[int] | set[int] = frozenset()) -> None:
        """Buffer one frame (the arguments of :func:`build_frame`)."""
        self.add_built_frame(build_frame(obs, action, task, subtask_index, move_index, symbolic_state,
                                         grasped, self.labels))

    def add_built_frame(self, frame: dict) -> None:
        """Buffer one frame made by :func:`build_frame` (LeRobot consumes the dict)."""
        self.dataset.add_frame(frame)

    def discard_episode(self) -> None:
        """Drop the frames of the episode in progress (a failed demonstration)."""
        if self.dataset.episode_buffer is not None and self.dataset.episode_buffer["size"] > 0:
            self.dataset.clear_episode_buffer()

    def save_episode(self, then: Callable[[], None] | None = None,
                     videos: Mapping[str, EpisodeVideo] | None = None) -> None:
        """Write the buffered episode, close the files, reopen for the next one.

        ``then`` runs once the episode is saved, before its checkpoint is dropped (the
        collection's own record of the episode): a kill before the checkpoint is gone rolls
        the save back on ``--resume``. ``videos``: every video feature's MP4, encoded where
        the frames were made (the buffered frames are then :class:`FrameInVideo`). The files
        are the same bytes for the same episodes written to the same path, in any process
        (:meth:`_reproducible_save`).
        """
        take_checkpoint(self.root)
        self._reproducible_save(videos or {})
        self.dataset.finalize()
        if then is not None:
            then()
        drop_checkpoint(self.root)
        old = self._generation
        self._generation += 1
        self._use_cache(self._generation)
        self.dataset = self._open()
        self._accept_encoded_images()
        shutil.rmtree(self._hf_cache / str(old), ignore_errors=True)

    def _open(self):
        """The dataset on disk, open for appending episodes.

        With ``light_reopen`` LeRobot's own constructor runs without loading the rows
        (``load_hf_dataset``, which copies every row so far into an Arrow cache); the rows
        are marked not loaded, so anything that reads them loads them first (LeRobot's
        lazy loading after a save). Writing needs only the metadata: the next episode goes
        to a new data file either way, as after a full reopen."""
        if not self.speedups.light_reopen:
            return self._cls(self.repo_id, root=self.root, vcodec=self.vcodec)
        # LeRobot 0.4.4 (pinned) has no option for either step: they are replaced for the call
        with mock.patch.multiple(self._cls, load_hf_dataset=lambda _self: None,
                                 _check_cached_episodes_sufficient=lambda _self: True):
            dataset = self._cls(self.repo_id, root=self.root, vcodec=self.vcodec)
        dataset._lazy_loading = True
        return dataset

    def _accept_encoded_images(self) -> None:
        """Let this dataset's image writing store :class:`EncodedImage` bytes as they are,
        and write image features at this writer's PNG level."""
        save = self.dataset._save_image
        level = self.png_level
        video = self.video

        def save_image(image, fpath, compress_level: int = 1) -> None:
            if not video:
                compress_level = level
            if isinstance(image, FrameInVideo):
                if not video:
                    raise ValueError(f"{fpath}: a frame of a worker's video, but this collection stores PNG frames")
                return  # its episode's MP4 comes with save_episode
            if not isinstance(image, EncodedImage):
                save(image, fpath, compress_level)
            elif image.compress_level != compress_level:
                raise ValueError(f"{fpath}: a frame encoded at PNG level {image.compress_level}, "
                                 f"but LeRobot writes level {compress_level}")
            else:
                Path(fpath).write_bytes(image.png)

        self.dataset._save_image = save_image

    def _reproducible_save(self, videos: Mapping[str, EpisodeVideo]) -> None:
        """``save_episode`` without what would differ from process to process.

        LeRobot orders new task indices, an episode's ``tasks`` and ``meta/stats.json`` by
        ``set``s of strings (which follow the process's string hash seed): tasks are
        registered here in the order they first appear, the episode's list is put in that
        order before it is written, and the stats are rewritten in the features' order.
        (The Hugging Face fingerprint in each data file hashes the episode's temporary image
        paths, so the bytes also depend on the output directory's path.)
        """
        from lerobot.datasets.utils import write_stats

        meta = self.dataset.meta
        episode = self.num_episodes
        tasks = list(dict.fromkeys(self.dataset.episode_buffer["task"]))
        known = set() if meta.tasks is None else set(meta.tasks.index)
        if any(t not in known for t in tasks):
            meta.save_episode_tasks([t for t in tasks if t not in known])
        if videos:
            self._save_with_videos(videos)
        elif self.speedups.exact_image_stats:
            import lerobot.datasets.lerobot_dataset as lds

            from hanoi_env.collect import frame_stats

            with mock.patch.object(lds, "compute_episode_stats", frame_stats.compute_episode_stats):
                self.dataset.save_episode()
        else:
            self.dataset.save_episode()
        buffered = getattr(meta, "metadata_buffer", None)
        if buffered and buffered[-1].get("episode_index") == [episode]:  # not yet written (finalize writes it)
            buffered[-1]["tasks"] = [tasks]
        stats = meta.stats
        order = [k for k in self.dataset.features if k in stats] + sorted(set(stats) - set(self.dataset.features))
        meta.stats = {k: stats[k] for k in order}
        write_stats(meta.stats, self.root)

    def _save_with_videos(self, videos: Mapping[str, EpisodeVideo]) -> None:
        """LeRobot's ``save_episode`` with each video feature's MP4 and statistics given:
        its encoding step (``_encode_temporary_episode_video``) places the given file where
        it would have encoded one, and its statistics take the given entries (LeRobot 0.4.4
        has no option for either)."""
        import lerobot.datasets.lerobot_dataset as lds
        from lerobot.datasets.utils import DEFAULT_IMAGE_PATH

        from hanoi_env.collect import frame_stats

        missing = sorted(set(self.dataset.meta.video_keys) - set(videos))
        if missing or not self.video:
            raise ValueError(f"save_episode(videos=...) needs an MP4 of every video feature; missing {missing}")
        root = self.root

        def place(video_key: str, episode_index: int) -> Path:  # what _encode_video_worker returns
            path = Path(tempfile.mkdtemp(dir=root)) / f"{video_key}_{episode_index:03d}.mp4"
            path.write_bytes(videos[video_key].mp4)
            frames = root / DEFAULT_IMAGE_PATH.format(image_key=video_key, episode_index=episode_index, frame_index=0)
            shutil.rmtree(frames.parent, ignore_errors=True)  # as LeRobot removes the encoded PNGs' folder
            return path

        given = {key: video.stats for key, video in videos.items()}
        with mock.patch.object(lds, "compute_episode_stats",
                               functools.partial(frame_stats.compute_episode_stats, given=given)), \
                mock.patch.object(self.dataset, "_encode_temporary_episode_video", place):
            self.dataset.save_episode(parallel_encoding=False)

    def _use_cache(self, generation: int) -> None:
        import datasets

        datasets.config.HF_DATASETS_CACHE = self._hf_cache / str(generation)  # read by each new load

    def close(self) -> None:
        self.discard_episode()
        self.dataset.finalize()
        shutil.rmtree(self._hf_cache, ignore_errors=True)
