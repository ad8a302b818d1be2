"""Parallel collection (``hanoi-env collect --workers N``): simulate in N processes, write in one.

Each of N ``spawn``-ed worker processes (not ``fork``: an EGL context and a forked MuJoCo
do not mix) keeps one environment and runs whole specs (every attempt, as
:func:`~hanoi_env.collect.runner.run_attempts` does in a serial collection). A worker
records the rows it would have handed to the dataset writer (:func:`build_frame`'s dicts),
its two camera frames already encoded as the PNG files LeRobot would write of them (the
same PIL call and compress level: half the serial writer's time is this encoding) or, in a
video collection, as the episode's two MP4s and their statistics, made as LeRobot makes
them (:mod:`hanoi_env.collect.video`: no PNG is made at all), and stages them, with the
outcome, as one file ``OUT/.staging/episode-NNNNNN.npz`` (written to a temporary name, then
renamed: a staged file is always whole).

This process adds the staged episodes to the LeRobot dataset strictly in spec order,
through the same :class:`~hanoi_env.collect.writer.DatasetWriter` calls as a serial
collection (the PNG bytes stored where LeRobot would encode: :class:`EncodedImage`), so
the dataset (frames, labels, stats, node transitions, every file) is the same, byte for
byte. A staged file is deleted only after its episode is saved and recorded. Episodes
that finished out of order wait on disk, so a kill loses only the episodes being
simulated; ``--resume`` re-uses every staged file whose header matches its spec and the
collection (preset, seed, blocks, prompt, video, attempts, format version) and simulates
the rest. At most ``2 * N`` specs are handed out ahead of the next one to write, which
bounds the staging area (an nsm episode stages about 25 MB, a 3-block vla-300 game about
3 MB; a video worker holds its episode's frames in memory until it encodes them, about
0.5 GB for a 3-block game). A worker that dies with a
spec (killed, out of memory) ends the collection with :class:`WorkerError` instead of a
wait that never ends.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import shutil
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hanoi_env.collect.codecs import VideoEncoding
from hanoi_env.collect.presets import PRESETS, EpisodeSpec
from hanoi_env.collect.runner import (
    DEFAULT_CAMERA_SIZE,
    STAGING,
    VERSION,
    EpisodeOutcome,
    make_collection_env,
    run_attempts,
)
from hanoi_env.collect.writer import (
    IMAGE_KEYS,
    EncodedImage,
    EpisodeVideo,
    FrameInVideo,
    build_frame,
    encode_png,
)

__all__ = ["STAGING", "WorkerConfig", "WorkerError", "parallel_outcomes", "staged_path"]

STAGED_FORMAT = "hanoi-staged-episode"
LOOKAHEAD = 2  # specs handed out per worker ahead of the next one to write


class WorkerError(RuntimeError):
    """A worker process died (killed, out of memory) while it simulated an episode."""


@dataclass(frozen=True)
class WorkerConfig:
    """What a worker needs to simulate a spec exactly as a serial collection would."""

    preset: str
    n_blocks: int
    prompt: str | None
    max_attempts: int
    seed: int
    video: bool
    png_level: int  # the level the writer stores PNG frames at (png_compress_level)
    render_unrecorded: bool = True
    encoding: VideoEncoding | None = None  # a video collection's (the workers encode the episodes' MP4s)
    camera_size: int = DEFAULT_CAMERA_SIZE  # the side of both cameras' frames

    def header(self, spec: EpisodeSpec) -> dict[str, Any]:
        """What a staged file of ``spec`` must say to be re-used."""
        return {"format": STAGED_FORMAT, "version": VERSION, "config": asdict(self), "spec": spec.to_dict()}


class EpisodeRecorder:
    """The writer a worker hands to ``run_attempts``: keeps each row in memory, its camera
    frames encoded as the PNGs LeRobot would write (the writer's largest cost, done here),
    or, with ``encoding`` (a video collection), as they are, for :meth:`encode_videos`."""

    def __init__(self, labels: bool, compress_level: int, encoding: VideoEncoding | None = None) -> None:
        self.labels = labels
        self.compress_level = compress_level
        self.encoding = encoding
        self.frames: list[dict] = []
        self.image_shapes: dict[str, list[int]] = {}

    def add_frame(self, obs, action, task: str, subtask_index: int, move_index: int,
                  symbolic_state: list[int], grasped: frozenset[int] | set[int] = frozenset()) -> None:
        frame = build_frame(obs, action, task, subtask_index, move_index, symbolic_state, grasped, self.labels)
        for key in IMAGE_KEYS:
            self.image_shapes[key] = list(frame[key].shape)
            if self.encoding is None:
                frame[key] = encode_png(frame[key], self.compress_level)
            else:  # kept until the episode ends: a copy, whatever the renderer does with its buffer
                frame[key] = np.array(frame[key], dtype=np.uint8, copy=True)
        self.frames.append(frame)

    def discard_episode(self) -> None:
        self.frames = []

    def encode_videos(self, work_dir: Path) -> dict[str, EpisodeVideo]:
        """Each camera's MP4 of the recorded episode and its statistics (the frames are
        then dropped from the rows)."""
        from hanoi_env.collect.video import encode_video, video_stats
        from hanoi_env.spec import CONTROL_FREQ

        videos = {}
        for key in IMAGE_KEYS:
            frames = [f.pop(key) for f in self.frames]
            path = work_dir / f"{key}.{os.getpid()}.mp4"
            try:
                encode_video(frames, path, CONTROL_FREQ, self.encoding)
                videos[key] = EpisodeVideo(path.read_bytes(), video_stats(frames))
            finally:
                path.unlink(missing_ok=True)
        return videos


def feed_recorded(writer, recorder: EpisodeRecorder) -> dict[str, EpisodeVideo]:
    """Encode a video recorder's episode and hand its rows to ``writer`` (the serial
    collection's path for an encoding LeRobot cannot make); returns the MP4s for the
    writer's ``save_episode``."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="hanoi-encode-") as work:
        videos = recorder.encode_videos(Path(work))
    for frame in recorder.frames:
        for key in videos:
            frame[key] = FrameInVideo.of(tuple(recorder.image_shapes[key]))
        writer.add_built_frame(frame)
    return videos


def staged_path(out: Path, index: int) -> Path:
    """Where spec ``index``'s staged episode lives."""
    return Path(out) / STAGING / _staged_name(index)


def _staged_name(index: int) -> str:
    return f"episode-{index:06d}.npz"


def _write_staged(path: Path, header: dict, outcome: EpisodeOutcome, frames: list[dict],
                  image_shapes: dict[str, list[int]] | None = None,
                  videos: dict[str, EpisodeVideo] | None = None) -> None:
    """One staged episode, atomically: header + outcome as JSON, the rows as stacked columns
    (PNG frames as one byte column ``png:KEY`` cut at ``png-offsets:KEY``; a camera's MP4 as
    the byte column ``mp4:KEY`` and its statistics as ``stats:KEY:NAME``)."""
    videos = videos or {}
    meta = {**header, "ok": outcome.ok, "attempt_spec": outcome.spec.to_dict(), "record": outcome.record,
            "failures": outcome.failures, "tasks": [f["task"] for f in frames], "image_shapes": image_shapes or {},
            "videos": {key: list(video.stats) for key, video in videos.items()}}  # in LeRobot's order
    columns = {}
    for key, video in videos.items():
        columns[f"mp4:{key}"] = np.frombuffer(video.mp4, dtype=np.uint8)
        columns.update({f"stats:{key}:{name}": value for name, value in video.stats.items()})
    for key in frames[0] if frames else {}:
        if key in meta["image_shapes"]:
            pngs = [f[key] for f in frames]
            columns[f"png:{key}"] = np.frombuffer(b"".join(pngs), dtype=np.uint8)
            columns[f"png-offsets:{key}"] = np.cumsum([0] + [len(b) for b in pngs], dtype=np.int64)
        elif key != "task":
            columns[key] = np.stack([f[key] for f in frames])
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")
    with open(tmp, "wb") as f:
        np.savez(f, meta=np.array(json.dumps(meta)), **columns)
    os.replace(tmp, path)


def _read_staged(path: Path) -> tuple[dict, dict[str, np.ndarray]] | None:
    """A staged file's header and columns (None if it cannot be read)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            columns = {k: z[k] for k in z.files if k != "meta"}
    except (OSError, ValueError, KeyError, json.JSONDecodeError):
        return None
    return meta, columns


def _outcome(meta: dict) -> EpisodeOutcome:
    spec = meta["attempt_spec"]
    spec = EpisodeSpec(spec["index"], spec["kind"], tuple(spec["block_ids"]), spec["initial"], spec["goal"],
                       spec["reset_seed"])
    return EpisodeOutcome(spec, bool(meta["ok"]), meta["record"], meta["failures"])


# -- worker side ------------------------------------------------------------------------------

_ENV = None
_STATE: dict[str, Any] = {}


def _init_worker(config: WorkerConfig, staging: str, parent_pid: int) -> None:
    """Pool initializer: Ctrl-C is the parent's business; the env is built on the first spec;
    a worker whose parent is gone (killed) exits."""
    import signal
    import threading

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _STATE.update(config=config, staging=Path(staging))
    if config.video:
        from hanoi_env.collect.codecs import quiet_encoders

        quiet_encoders()
    threading.Thread(target=_exit_when_orphaned, args=(parent_pid,), daemon=True).start()


def _exit_when_orphaned(parent_pid: int, period_s: float = 0.5) -> None:
    import time

    while os.getppid() == parent_pid:
        time.sleep(period_s)
    os._exit(1)


def _close_env() -> None:
    global _ENV
    if _ENV is not None:
        _ENV.close()
        _ENV = None


def _claim_name(index: int, pid: int) -> str:
    return f"claim-{index:06d}.{pid}"


def _simulate(spec: EpisodeSpec) -> int:
    """Run ``spec``'s attempts and stage the outcome; returns the spec's index.

    While it runs, ``claim-NNNNNN.PID`` in the staging folder says which process has it, so
    the writer notices a worker that died with it (a pool does not)."""
    global _ENV
    config: WorkerConfig = _STATE["config"]
    claim = _STATE["staging"] / _claim_name(spec.index, os.getpid())
    claim.touch()
    first = _ENV is None
    if first:
        _ENV = make_collection_env(config.n_blocks, config.camera_size)
    recorder = EpisodeRecorder(PRESETS[config.preset]["labels"], config.png_level,
                               config.encoding if config.video else None)
    outcome = run_attempts(_ENV, spec, recorder, config.preset, config.prompt, config.max_attempts,
                           config.render_unrecorded)
    videos = recorder.encode_videos(_STATE["staging"]) if outcome.ok and recorder.encoding else {}
    if first:
        # After the first render, so it runs before MuJoCo's own EGL teardown (atexit is
        # last-in first-out): the GL context is freed while EGL is still up.
        import atexit

        atexit.register(_close_env)
    frames = recorder.frames if outcome.ok else []
    _write_staged(_STATE["staging"] / _staged_name(spec.index), config.header(spec), outcome, frames,
                  recorder.image_shapes, videos)
    claim.unlink()
    return spec.index


# -- writer side ------------------------------------------------------------------------------


def _reusable(out: Path, specs: list[EpisodeSpec], config: WorkerConfig) -> set[int]:
    """Indices of ``specs`` whose staged file matches; every other staged file is deleted."""
    staging = Path(out) / STAGING
    wanted = {spec.index: spec for spec in specs}
    keep: set[int] = set()
    for path in sorted(staging.glob("*")):
        spec = wanted.get(_index_of(path))
        staged = _read_staged(path) if spec is not None else None
        if staged is not None and all(staged[0].get(k) == v for k, v in config.header(spec).items()):
            keep.add(spec.index)
        else:  # a temporary file, another collection's, a saved episode's, or unreadable
            path.unlink()
    return keep


def _index_of(path: Path) -> int | None:
    name = path.name
    if not (name.startswith("episode-") and name.endswith(".npz") and name[8:14].isdigit() and len(name) == 18):
        return None
    return int(name[8:14])


def _feed(writer, columns: dict[str, np.ndarray], meta: dict) -> dict[str, EpisodeVideo]:
    """Hand a staged episode's rows to the writer, as the serial collection does (its
    frames already PNG-encoded: :class:`EncodedImage`, or in the staged MP4s:
    :class:`FrameInVideo`); returns the MP4s for the writer's ``save_episode``."""
    level = meta["config"]["png_level"]
    shapes = {key: tuple(shape) for key, shape in meta["image_shapes"].items()}
    videos = {key: EpisodeVideo(columns.pop(f"mp4:{key}").tobytes(),
                                {name: columns.pop(f"stats:{key}:{name}") for name in names})
              for key, names in meta.get("videos", {}).items()}
    pngs = {key: (columns.pop(f"png:{key}"), columns.pop(f"png-offsets:{key}")) for key in shapes
            if key not in videos}
    for i, task in enumerate(meta["tasks"]):
        frame = {k: v[i] for k, v in columns.items()}
        for key, (data, offsets) in pngs.items():
            frame[key] = EncodedImage.of(data[offsets[i]:offsets[i + 1]].tobytes(), level, shapes[key])
        for key in videos:
            frame[key] = FrameInVideo.of(shapes[key])
        frame["task"] = task
        writer.add_built_frame(frame)
    return videos


def parallel_outcomes(out: Path, specs: list[EpisodeSpec], writer, config: WorkerConfig,
                      workers: int) -> Iterator[EpisodeOutcome]:
    """Each spec's outcome in spec order, a successful one's frames in ``writer``'s buffer.

    The caller saves the episode before asking for the next; its staged file is deleted then.
    """
    staging = Path(out) / STAGING
    staging.mkdir(parents=True, exist_ok=True)
    staged = _reusable(out, specs, config)
    queue = [spec for spec in specs if spec.index not in staged]
    # no more processes than episodes to simulate (none when every one is staged)
    pool = mp.get_context("spawn").Pool(min(workers, len(queue)), initializer=_init_worker,
                                        initargs=(config, str(staging), os.getpid())) if queue else None
    position_of = {spec.index: i for i, spec in enumerate(specs)}
    pending: dict[int, Any] = {}
    finished = False
    try:
        for position, spec in enumerate(specs):
            while queue and position_of[queue[0].index] < position + LOOKAHEAD * workers:
                job = queue.pop(0)
                pending[job.index] = pool.apply_async(_simulate, (job,))
            if spec.index in pending:
                _wait(pending.pop(spec.index), staging, spec.index)
            yield _load(writer, staged_path(out, spec.index))
            staged_path(out, spec.index).unlink()
        finished = True
    finally:
        if pool is not None:
            if finished:
                pool.close()  # workers leave through their exit handlers (GL teardown)
            else:
                pool.terminate()  # an error, Ctrl-C or an early close: in-flight episodes are lost
            pool.join()
        if finished:
            shutil.rmtree(staging, ignore_errors=True)


def _wait(result, staging: Path, index: int, poll_s: float = 1.0) -> None:
    """Wait for spec ``index``'s worker; :class:`WorkerError` if the process that claimed it is gone."""
    while not result.ready():
        result.wait(poll_s)
        for claim in staging.glob(f"claim-{index:06d}.*"):
            pid = int(claim.name.rpartition(".")[2])
            if not result.ready() and not _alive(pid):
                raise WorkerError(f"worker process {pid} died while it simulated episode {index} (killed, or out "
                                  "of memory?); every episode written is kept: continue with --resume")
    result.get()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process now has the number
        return True
    return True


def _load(writer, path: Path) -> EpisodeOutcome:
    staged = _read_staged(path)
    if staged is None:
        raise RuntimeError(f"staged episode {path} cannot be read")
    meta, columns = staged
    outcome = _outcome(meta)
    if outcome.ok:
        outcome.videos = _feed(writer, columns, meta)
    return outcome
