"""Collect expert demonstrations into a LeRobot dataset (resumable, failures discarded).

Layout of an output directory::

    DIR/                       the LeRobot dataset root (data/, meta/, videos/)
    DIR/hanoi_collection.json  what is being collected (preset, seed, sizes, the block catalogue:
                               id, name, colour, half size); checked on --resume
    DIR/hanoi_episodes.jsonl   one line per saved episode: its spec, result and move records
    DIR/node_transitions.json  (nsm presets) the node-transition file, rewritten after each episode
    DIR/.staging/              (--workers > 1, while collecting) simulated episodes waiting for
                               their turn to be written (``hanoi_env.collect.parallel``)
    DIR/.hanoi_checkpoint/     (during a save) what --resume rolls an interrupted save back to
                               (``hanoi_env.collect.writer``)

nsm presets also write per-frame training labels (``label.block_pos`` etc., see
``hanoi_env.collect.writer``) for perception.

Each episode's spec is fixed by the preset and seed, so ``--resume`` continues with the
next spec not yet saved. A failed demonstration is discarded (never written) and counted.
With ``workers`` > 1 the episodes are simulated in parallel processes and written here in
spec order: the same files, byte for byte, as one worker writes to the same path.

Collection format versions (``hanoi_collection.json``'s ``"version"``; what the dataset's
columns mean, see ``hanoi_env.collect.writer``):

- 1: ``observation.state[3:6]`` was the grip site's orientation as axis-angle with the
  quaternion's sign flipped to ``w >= 0`` (angle in [0, pi]).
- 2: ``observation.state[3:6]`` is robosuite's ``robot0_eef_quat`` (the hand
  body) through robosuite's ``quat2axisangle``, no sign flip (angle in [0, 2 pi], about
  (3.14, 0, 0.2) at the start). The environment's dynamics changed too (OSC torques at
  every physics substep, robosuite's initial joint noise, settling steps in every reset),
  so the same spec gives other trajectories, actions and frames.
- 3: nsm presets record whole demonstrations: an episode no longer stops at the
  step the environment reports success (mid-release) but goes on through the expert's
  release, retract to the transit height and settle steps, so the skills learn the whole
  release sub-step and how a move ends; and each starts with the arm moved (unrecorded) to
  a seeded point over the areas (``ARM_START_LOW``/``HIGH``), where the moves of a longer
  game start, instead of the home pose only. nsm presets store lossless PNG frames by
  default. vla-300 episodes are unchanged.
- 4 (current): the nsm arm starts reach down to 0.90 m, below the 3-block transit heights
  (raised clear of nearby stacks, reached over-then-down), so demonstrations show the rise
  that a move starting low beside a stack needs (:func:`arm_start_target`).

Datasets of different versions must not be mixed: ``--resume`` on another version, and
:func:`read_manifest` (``hanoi-env show`` / ``stats``), refuse it, naming both versions.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from hanoi_env.collect.node_transitions import NodeTransitionBuilder
from hanoi_env.collect.presets import PRESETS, EpisodeSpec, episode_specs
from hanoi_env.collect.speedups import Speedups
from hanoi_env.spec import CAMERA_SIZE_RANGE, EEF_POS
from hanoi_env.task import model_block_count

if TYPE_CHECKING:
    from collections.abc import Iterator

    import numpy as np

__all__ = ["FORMAT", "VERSION", "CollectionError", "CollectionSummary", "EpisodeOutcome", "Speedups", "collect",
           "read_manifest", "run_attempts"]

MANIFEST = "hanoi_collection.json"
EPISODES = "hanoi_episodes.jsonl"
NODE_FILE = "node_transitions.json"
STAGING = ".staging"  # parallel collection: simulated episodes waiting to be written
MAX_ATTEMPT_STEPS_PER_MOVE = 600
DEFAULT_CAMERA_SIZE = 256  # the benchmark protocol's frames (the env's default)
FORMAT = "hanoi-collection"
# Bump when a column's meaning or the environment's dynamics change (module docstring).
VERSION = 4


class CollectionError(ValueError):
    """Bad collection arguments or an output directory that does not match."""


@dataclass
class CollectionSummary:
    saved: int = 0
    failed: int = 0
    frames: int = 0
    seconds: float = 0.0
    skipped_existing: int = 0
    failures: list[dict] = field(default_factory=list)


def _manifest(preset: str, episodes: int, seed: int, n_blocks: int, prompt: str | None, video: bool,
              png_level: int | None, encoding=None, camera_size: int = DEFAULT_CAMERA_SIZE) -> dict:
    from hanoi_env import __version__
    from hanoi_env.task import BLOCKS

    return {"format": FORMAT, "version": VERSION, "generator": f"hanoi-env {__version__}", "preset": preset,
            "episodes": episodes, "seed": seed, "n_blocks": n_blocks, "prompt": prompt, "video": video,
            # the zlib level of the PNG frames of image features (None with video features)
            "png_level": png_level,
            # the video features' encoding: LeRobot's codec, crf and the encoder's speed preset
            # (None: LeRobot's); all None with PNG frames
            "vcodec": None if encoding is None else encoding.vcodec,
            "crf": None if encoding is None else encoding.crf,
            "encoder_preset": None if encoding is None else encoding.preset,
            # the side of both cameras' square frames (256 for a manifest that names none)
            "camera_size": camera_size,
            # the block catalogue (the same entries as an episode's reset info), for readers
            # that must not import hanoi-env (perception training in nsm-agent)
            "blocks": [{"id": b.id, "name": b.name, "colour": b.colour, "half_size": b.half_size}
                       for b in BLOCKS.values()]}


def read_manifest(root: Path) -> dict | None:
    """``root``'s collection manifest, or None if it has none.

    Raises :class:`CollectionError` when it is not a hanoi collection or was written in
    another format version than this hanoi-env's (naming both: such data means something
    else, see the module docstring).
    """
    path = Path(root) / MANIFEST
    if not path.exists():
        return None
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise CollectionError(f"{path} is not valid JSON ({e})") from e
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        got = manifest.get("format") if isinstance(manifest, dict) else type(manifest).__name__
        raise CollectionError(f"{path} is not a {FORMAT!r} manifest (format {got!r})")
    version = manifest.get("version")
    if version != VERSION:
        generator = manifest.get("generator", "an unknown generator")
        if isinstance(version, int) and version > VERSION:
            advice = "upgrade hanoi-env to read it"
        else:
            advice = ("its data mean something else (observation.state, dynamics: hanoi_env.collect.runner's "
                      "docstring lists the versions); re-collect it (into a new directory, or with --overwrite)")
        raise CollectionError(
            f"{path}: collection format version {version!r} (written by {generator}), but this hanoi-env "
            f"reads and writes version {VERSION}; {advice}"
        )
    return manifest


def _check_out_dir(out: Path) -> None:
    """``out`` must be a folder (or not exist yet) under a folder this process can write."""
    if out.exists() and not out.is_dir():
        raise CollectionError(f"--out {out} is a file; give a folder for the dataset")
    existing = next((p for p in (out, *out.parents) if p.exists()), None)
    if existing is not None and not existing.is_dir():
        raise CollectionError(f"--out {out}: {existing} is a file, not a folder")
    if existing is not None and not os.access(existing, os.W_OK | os.X_OK):
        raise CollectionError(f"--out {out}: {existing} is not writable")


def _png_level(out: Path, video: bool, png_level: int | None, resume: bool) -> int | None:
    """The PNG level of the collection's image frames (None with video features).

    A resumed collection keeps the level it was started with (LeRobot's 6 for one whose
    manifest names none: written before the level was a setting); asking for another is
    a :class:`CollectionError`."""
    from hanoi_env.collect.writer import DEFAULT_PNG_LEVEL, LEROBOT_PNG_LEVEL, check_png_level

    if png_level is not None:
        try:
            check_png_level(png_level)
        except ValueError as e:
            raise CollectionError(str(e)) from None
    if video:
        if png_level is not None:
            raise CollectionError("png_level applies to PNG frames; this collection stores video")
        return None
    old = read_manifest(out) if resume else None
    if old is not None:
        started = old.get("png_level", LEROBOT_PNG_LEVEL) if not old.get("video") else None
        if started is not None and png_level not in (None, started):
            raise CollectionError(f"--resume with png_level {png_level}, but {out / MANIFEST} was started at "
                                  f"level {started}; resume without --png-level, or collect again")
        if started is not None:
            return int(started)
    return DEFAULT_PNG_LEVEL if png_level is None else png_level


def _video_encoding(out: Path, video: bool, vcodec: str | None, crf: int | None, preset: str | int | None,
                    resume: bool):
    """The encoding of the collection's video features (None with PNG frames).

    A resumed collection keeps the encoding it was started with (LeRobot's crf 30 and preset
    for one whose manifest names none; LeRobot's AV1 for one that names no codec: written
    before these were settings); asking for another is a :class:`CollectionError` (one
    dataset's episodes are one encoding)."""
    from hanoi_env.collect.codecs import LEROBOT_CRF, LEROBOT_VCODEC, VideoEncoding, video_encoding

    asked = {"vcodec": vcodec, "crf": crf, "encoder preset": preset}
    try:
        wanted = video_encoding(vcodec, crf, preset)
    except ValueError as e:
        raise CollectionError(str(e)) from None
    if not video:
        if given := [name for name, value in asked.items() if value is not None]:
            raise CollectionError(f"{given[0]} applies to video features; this collection stores PNG frames "
                                  "(pass --video to store video)")
        return None
    old = read_manifest(out) if resume else None
    if old is None or not old.get("video"):
        return wanted
    started = VideoEncoding(old.get("vcodec") or LEROBOT_VCODEC, old.get("crf", LEROBOT_CRF),
                            old.get("encoder_preset"))
    for name, value, kept in (("vcodec", vcodec, started.vcodec), ("crf", crf, started.crf),
                              ("encoder preset", preset, started.preset)):
        if value is not None and str(value) != str(kept):
            raise CollectionError(f"--resume with {name} {value}, but {out / MANIFEST} was started with "
                                  f"{started.describe()}; resume without --{name.replace(' ', '-')}, "
                                  "or collect again")
    return started


def check_camera_size(camera_size: object) -> int:
    """``camera_size`` as an int in CAMERA_SIZE_RANGE, else :class:`CollectionError`."""
    low, high = CAMERA_SIZE_RANGE
    if isinstance(camera_size, bool) or not isinstance(camera_size, int) or not low <= camera_size <= high:
        raise CollectionError(f"camera size must be an integer from {low} to {high} pixels, got {camera_size!r}")
    return camera_size


def _camera_size(out: Path, camera_size: int | None, resume: bool) -> int:
    """The side of the collection's camera frames: a resumed collection keeps its own."""
    if camera_size is not None:
        check_camera_size(camera_size)
    old = read_manifest(out) if resume else None
    if old is not None:
        started = int(old.get("camera_size", DEFAULT_CAMERA_SIZE))
        if camera_size not in (None, started):
            raise CollectionError(f"--resume with camera size {camera_size}, but {out / MANIFEST} was started "
                                  f"with {started}; resume without --camera-size, or collect again")
        return started
    return DEFAULT_CAMERA_SIZE if camera_size is None else camera_size


def _prepare_dir(out: Path, manifest: dict, resume: bool, overwrite: bool) -> list[dict]:
    """Check or create the output directory; returns the records already saved."""
    if out.exists() and any(out.iterdir()):
        if overwrite:
            shutil.rmtree(out)
        elif not resume:
            raise CollectionError(f"output directory {out} exists and is not empty; pass --resume or --overwrite")
    if resume and (out / MANIFEST).exists():
        old = read_manifest(out)  # refuses another format version: never mix versions in one dataset
        # (encoding and camera size are checked by _video_encoding and _camera_size)
        keys = ("preset", "seed", "n_blocks", "prompt", "video")
        diff = {k: (old.get(k), manifest[k]) for k in keys if old.get(k) != manifest[k]}
        if diff:
            raise CollectionError(f"--resume with different settings than {out / MANIFEST}: {diff}")
        records = []
        if (out / EPISODES).exists():
            for line in (out / EPISODES).read_text().splitlines():
                if line.strip():
                    records.append(json.loads(line))
        return records
    if resume and out.exists() and any(out.iterdir()):
        raise CollectionError(f"{out} has no {MANIFEST}: it is not a collection this tool can resume")
    return []


# Box the arm is sent to before an nsm demonstration starts (grip site, world frame, metres):
# over all three areas, from below the 3-block transit heights (0.96-0.97 m: the expert first
# rises, as a move that starts low beside a stack must) to above them, where a move of a
# longer game begins. The grip site never starts less than ARM_START_CLEARANCE above a block
# top within ARM_START_RADIUS of it (horizontally), so no start touches a stack.
ARM_START_LOW = (-0.08, -0.24, 0.90)
ARM_START_HIGH = (0.08, 0.26, 1.04)
ARM_START_CLEARANCE = 0.03  # the expert's own margin over the stack it passes in transit
ARM_START_RADIUS = 0.08  # a block's half size (<= 3 cm) plus half the open fingers' span (4 cm)


def arm_start_target(seed: int, block_tops: np.ndarray) -> np.ndarray:
    """The seeded grip-site start of a demonstration, raised clear of nearby blocks.

    ``block_tops`` (N, 3): each block's top centre. A point is drawn uniformly from the
    ARM_START box; its height is raised to ARM_START_CLEARANCE above the highest block top
    within ARM_START_RADIUS of it horizontally.
    """
    import numpy as np

    target = np.random.default_rng([seed, 1]).uniform(ARM_START_LOW, ARM_START_HIGH)
    tops = np.asarray(block_tops, dtype=np.float64).reshape(-1, 3)
    near = np.hypot(*(tops[:, :2] - target[:2]).T) < ARM_START_RADIUS
    if near.any():
        target[2] = max(target[2], float(tops[near, 2].max()) + ARM_START_CLEARANCE)
    return target


def _move_arm_to_random_start(env, obs, seed: int, max_steps: int = 120, render: bool = True):
    """Drive the grip site to its seeded start (open gripper); not recorded.

    It moves over at its own height first (above every 3-block stack from the home pose)
    and then straight down, so it never sweeps through a stack on the way. Without
    ``render`` these steps render no camera (they are not stored) and the observation
    returned is rendered once at the end.
    """
    if not render:
        base = env.unwrapped  # past the wrappers: their checks expect the camera frames
        cameras, base.cameras = base.cameras, ()
        try:
            _drive_arm_to_start(base, obs, seed, max_steps)
        finally:
            base.cameras = cameras
        return base.observe()
    return _drive_arm_to_start(env, obs, seed, max_steps)


def _drive_arm_to_start(env, obs, seed: int, max_steps: int):
    import numpy as np

    from hanoi_env.scene import BLOCKS

    ids = [b for b in BLOCKS if b - 1 < len(obs["block_pos"])]
    tops = np.array([obs["block_pos"][b - 1] + [0.0, 0.0, BLOCKS[b].half_size] for b in ids])
    present = tops[:, 2] > 0.5  # blocks not in the scene are parked under the table
    target = arm_start_target(seed, tops[present])
    over = np.array([*target[:2], max(target[2], float(obs["state"][2]))])
    for waypoint, tol in ((over, 0.01), (target, 0.01)):
        for _ in range(max_steps):
            err = waypoint - np.asarray(obs["state"][EEF_POS], dtype=np.float64)
            if np.linalg.norm(err) < tol:
                break
            action = np.zeros(7)
            action[:3] = np.clip(12.0 * err, -0.6, 0.6)
            action[6] = -1.0
            obs, *_ = env.step(action)
    return obs


def _run_expert_episode(env, spec: EpisodeSpec, writer, prompt: str | None, complete: bool = False,
                        random_arm_start: bool = False, render_unrecorded: bool = True) -> tuple[bool, dict]:
    """One demonstration, frames streamed into the writer's episode buffer.

    With ``complete``, a successful episode goes on after the environment reports success
    until the expert's program ends (release, retract, settle); the episode then counts
    as a success only if the environment still reports it at the last step. With
    ``random_arm_start`` the arm first moves (unrecorded) to a seeded point over the areas,
    so demonstrations start from where moves of a game start, not only from the home pose.
    """
    from hanoi_env.expert import ScriptedExpert
    from hanoi_env.task import Configuration

    obs, info = env.reset(seed=spec.reset_seed, options={"initial": spec.initial, "goal": spec.goal})
    if random_arm_start:
        obs = _move_arm_to_random_start(env, obs, spec.reset_seed, render=render_unrecorded)
    expert = ScriptedExpert.from_reset_info(info)
    block_order = list(range(1, env.unwrapped.n_model_blocks + 1))
    config = Configuration.from_mapping(spec.initial)
    poses_first = {b: obs["block_pos"][b - 1].tolist() for b in config.blocks}
    limit = MAX_ATTEMPT_STEPS_PER_MOVE * max(1, len(expert.plan))
    steps, step_info = 0, {}
    first_frame: dict[int, int] = {}  # sub-task index -> first frame in this episode
    terminated = truncated = False
    while not expert.done and steps < limit:
        action = expert.act(obs)
        ann = expert.annotation
        if ann is None:  # the plan ended inside act(): nothing more to record
            break
        symbolic = Configuration.from_mapping(step_info["symbolic_state"]) if step_info else config
        first_frame.setdefault(ann.subtask_index, steps)
        writer.add_frame(obs, action, prompt or ann.command, ann.subtask_index, ann.move_index,
                         symbolic.state_vector(block_order), grasped=env.unwrapped.grasped_blocks())
        obs, _, terminated, truncated, step_info = env.step(action)
        steps += 1
        if truncated or (terminated and not (complete and step_info.get("success"))):
            break
    success = bool(step_info.get("success")) and not step_info.get("violation")
    record = {
        "steps": steps,
        "success": success,
        "termination": step_info.get("termination"),
        "subtasks_completed": step_info.get("subtasks_completed"),
        "subtasks_total": step_info.get("subtasks_total"),
        "poses_before": {str(b): p for b, p in poses_first.items()},
        "poses_after": {str(b): obs["block_pos"][b - 1].tolist() for b in config.blocks},
        "moves": [
            {"move_index": i, "block": m.block, "commands": [m.pick_command(), m.place_command()],
             "subtask_first_frame": [first_frame.get(2 * i), first_frame.get(2 * i + 1)]}
            for i, m in enumerate(expert.plan)
        ],
    }
    return success, record


def retry_spec(spec: EpisodeSpec, attempt: int) -> EpisodeSpec:
    """The spec of a retry: the same episode with another reset seed (attempt 0 is ``spec``)."""
    if attempt == 0:
        return spec
    return EpisodeSpec(spec.index, spec.kind, spec.block_ids, spec.initial, spec.goal,
                       spec.reset_seed + 7919 * attempt)


@dataclass
class EpisodeOutcome:
    """One spec's attempts: the kept attempt's spec and record, and the failed attempts."""

    spec: EpisodeSpec
    ok: bool
    record: dict
    failures: list[dict]
    # a parallel video collection's MP4 per camera (hanoi_env.collect.writer.EpisodeVideo)
    videos: dict = field(default_factory=dict)


def run_attempts(env, spec: EpisodeSpec, writer, preset: str, prompt: str | None,
                 max_attempts: int, render_unrecorded: bool = True) -> EpisodeOutcome:
    """Up to ``max_attempts`` demonstrations of ``spec``, frames into ``writer``.

    ``writer`` has ``add_frame`` and ``discard_episode`` (a :class:`DatasetWriter`, or a
    worker's recorder); a failed attempt's frames are discarded. On success the kept
    attempt's frames are left in the writer's buffer. Without ``render_unrecorded`` the
    steps that are not stored render no camera (the same stored frames).
    """
    failures: list[dict] = []
    options = PRESETS[preset]
    for attempt in range(max_attempts):
        attempt_spec = retry_spec(spec, attempt)
        ok, rec = _run_expert_episode(env, attempt_spec, writer, prompt, complete=options.get("complete", False),
                                      random_arm_start=options.get("random_arm_start", False),
                                      render_unrecorded=render_unrecorded)
        if ok:
            return EpisodeOutcome(attempt_spec, True, rec, failures)
        writer.discard_episode()
        failures.append({"spec": spec.index, "attempt": attempt, "termination": rec["termination"]})
    return EpisodeOutcome(attempt_spec, False, rec, failures)


def make_collection_env(n_blocks: int, camera_size: int = DEFAULT_CAMERA_SIZE):
    """The environment every demonstration runs in (images, and the block poses for labels;
    no episode cap: an attempt ends by the expert's own limits or no progress)."""
    import gymnasium as gym

    import hanoi_env  # noqa: F401

    env = gym.make("HanoiRobosuite-v0", n_blocks=n_blocks, obs_mode="rgb+state", no_progress_limit=750,
                   camera_size=camera_size, max_episode_steps=-1)
    env.unwrapped.steps_after_end = True  # complete presets record the release after success
    return env


def _serial_outcomes(specs: list[EpisodeSpec], writer, preset: str, n_blocks: int, prompt: str | None,
                     max_attempts: int, render_unrecorded: bool, camera_size: int = DEFAULT_CAMERA_SIZE,
                     encoding=None) -> Iterator[EpisodeOutcome]:
    """Each spec's outcome, simulated here, its frames streamed into ``writer``.

    A video ``encoding`` LeRobot's ``save_episode`` cannot make (another crf or preset) is
    made here as a parallel worker makes it: the frames are kept in memory, encoded into
    MP4s when the episode succeeds and handed to ``writer`` with them."""
    from hanoi_env.collect.parallel import EpisodeRecorder, feed_recorded

    env = make_collection_env(n_blocks, camera_size)
    try:
        for spec in specs:
            if encoding is None or encoding.is_lerobots:
                yield run_attempts(env, spec, writer, preset, prompt, max_attempts, render_unrecorded)
                continue
            recorder = EpisodeRecorder(PRESETS[preset]["labels"], writer.png_level, encoding)
            outcome = run_attempts(env, spec, recorder, preset, prompt, max_attempts, render_unrecorded)
            if outcome.ok:
                outcome.videos = feed_recorded(writer, recorder)
            yield outcome
    finally:
        env.close()


def check_workers(workers: object) -> int:
    """``workers`` as a positive int, else :class:`CollectionError`."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise CollectionError(f"workers must be a positive integer, got {workers!r}")
    return workers


def default_workers() -> int:
    """The CPUs this process may run on (``--workers``' default)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def collect(
    out: Path,
    preset: str,
    episodes: int | None = None,
    seed: int = 0,
    n_blocks: int = 3,
    prompt: str | None = None,
    video: bool | None = None,
    resume: bool = False,
    overwrite: bool = False,
    max_attempts: int = 3,
    progress: bool = True,
    workers: int = 1,
    png_level: int | None = None,
    speedups: Speedups | None = None,
    vcodec: str | None = None,
    camera_size: int | None = None,
    crf: int | None = None,
    encoder_preset: str | int | None = None,
) -> CollectionSummary:
    """Collect a preset into ``out`` (see the module docstring).

    ``workers`` > 1 simulates episodes in that many spawned processes
    (:mod:`hanoi_env.collect.parallel`); the dataset is the same, byte for byte.
    ``png_level``: the zlib level of PNG frames (image features; default
    ``DEFAULT_PNG_LEVEL``, or the level a resumed collection was started with). The pixels
    are the same at every level; the files' bytes and sizes are not. ``speedups``
    (:class:`~hanoi_env.collect.writer.Speedups`, all on by default) change how fast the
    same dataset is written, never what it holds. ``vcodec``, ``crf``, ``encoder_preset``: the
    video features' encoding (:func:`~hanoi_env.collect.codecs.video_encoding`: default
    ``DEFAULT_VIDEO_ENCODING``, h264 at crf 18, ``ultrafast``; a ``vcodec`` alone means
    LeRobot's encoding of it; a resumed collection keeps its own). ``camera_size``: the side
    of both cameras' square frames (default 256, the benchmark protocol's, or the size a
    resumed collection was started with; LIBERO's datasets use 128).
    """
    from tqdm import tqdm

    from hanoi_env.collect.writer import DatasetWriter, episodes_on_disk

    if preset not in PRESETS:
        raise CollectionError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
    if max_attempts < 1:
        raise CollectionError("max_attempts must be at least 1")
    check_workers(workers)
    specs = episode_specs(preset, episodes, seed, n_blocks)
    if video is None:
        video = bool(PRESETS[preset].get("video", True))
    speedups = Speedups() if speedups is None else speedups
    out = Path(out)
    _check_out_dir(out)
    png_level = _png_level(out, video, png_level, resume)
    encoding = _video_encoding(out, video, vcodec, crf, encoder_preset, resume)
    camera_size = _camera_size(out, camera_size, resume)
    manifest = _manifest(preset, len(specs), seed, n_blocks, prompt, video, png_level, encoding, camera_size)
    records = _prepare_dir(out, manifest, resume, overwrite)
    repo_id = f"hanoi-env/{preset}"
    writer_exists = resume and episodes_on_disk(out) > 0
    if resume and not writer_exists and out.exists():
        # killed before its first episode was saved: LeRobot cannot reopen a dataset without
        # episodes, and creates one only in a new directory, so this starts afresh
        shutil.rmtree(out)
        records = []
    writer = DatasetWriter(out, repo_id, video=video, resume=resume and writer_exists,
                           labels=PRESETS[preset]["labels"], png_level=png_level, speedups=speedups,
                           vcodec=None if encoding is None else encoding.vcodec,
                           image_size=camera_size, block_rows=model_block_count(n_blocks))
    # Records written after the last episode the dataset really holds are dropped (a kill
    # between the record and the dataset's own files).
    records = records[: writer.num_episodes]
    if len(records) < writer.num_episodes:
        raise CollectionError(
            f"{out} holds {writer.num_episodes} episodes but {EPISODES} describes only {len(records)}; "
            "collect again with --overwrite"
        )
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(manifest, indent=1))
    os.replace(tmp, out / MANIFEST)
    with open(out / EPISODES, "w") as f:  # rewrite: drops a dangling last line, if any
        for r in records:
            f.write(json.dumps(r) + "\n")

    nodes = None
    if PRESETS[preset]["node_transitions"]:
        source = {"generator": manifest["generator"], "preset": preset, "seed": seed, "dataset": repo_id}
        nodes = NodeTransitionBuilder.replay(
            source, ({"episode": r["dataset_episode"], **r["spec"], "before": r["spec"]["initial"],
                      "after": r["spec"]["goal"], "poses_before": r["poses_before"], "poses_after": r["poses_after"],
                      "commands": r["moves"][0]["commands"]} for r in records))
        if records:  # a kill after an episode's record but before this file was rewritten
            nodes.write(out / NODE_FILE)

    summary = CollectionSummary(skipped_existing=len(records))
    done_specs = {r["spec"]["index"] for r in records}
    todo = [spec for spec in specs if spec.index not in done_specs]
    t0 = time.perf_counter()
    bar = tqdm(total=len(specs), initial=len(done_specs), desc=f"collect {preset}", unit="ep", disable=not progress)
    if workers == 1:
        shutil.rmtree(out / STAGING, ignore_errors=True)  # a parallel run's leftovers: simulated again here
        outcomes = _serial_outcomes(todo, writer, preset, n_blocks, prompt, max_attempts,
                                    not speedups.skip_unrecorded_renders, camera_size, encoding)
    else:
        from hanoi_env.collect.parallel import WorkerConfig, parallel_outcomes

        config = WorkerConfig(preset, n_blocks, prompt, max_attempts, seed, video, writer.png_level,
                              not speedups.skip_unrecorded_renders, encoding, camera_size)
        outcomes = parallel_outcomes(out, todo, writer, config, workers)
    try:
        for outcome in outcomes:
            summary.failed += len(outcome.failures)
            summary.failures.extend(outcome.failures)
            if not outcome.ok:
                continue  # every attempt failed: this spec is left out, and counted
            rec = _save_outcome(out, writer, outcome, nodes)
            summary.saved += 1
            summary.frames += rec["steps"]
            bar.update(1)
            bar.set_postfix(frames=summary.frames, failed=summary.failed)
    finally:
        outcomes.close()  # stops the workers (if any) before the writer lets go of the dataset
        bar.close()
        writer.close()
        summary.seconds = time.perf_counter() - t0
    return summary


def _save_outcome(out: Path, writer, outcome: EpisodeOutcome, nodes: NodeTransitionBuilder | None) -> dict:
    """Save the buffered episode, append its record, update the node-transition file."""
    from hanoi_env.task import Configuration

    spec = outcome.spec
    rec = {"dataset_episode": writer.num_episodes, "spec": spec.to_dict(), **outcome.record}

    def record() -> None:  # inside the save's checkpoint: a kill before it is dropped undoes both
        with open(out / EPISODES, "a") as f:
            f.write(json.dumps(rec) + "\n")

    writer.save_episode(then=record, videos=outcome.videos)
    if nodes is not None:
        nodes.add_demonstration(
            rec["dataset_episode"], Configuration.from_mapping(spec.initial),
            Configuration.from_mapping(spec.goal),
            {int(k): v for k, v in rec["poses_before"].items()},
            {int(k): v for k, v in rec["poses_after"].items()},
            rec["moves"][0]["commands"] if rec["moves"] else [],
        )
        nodes.write(out / NODE_FILE)
    return rec


def as_jsonable(summary: CollectionSummary) -> dict:
    d = dict(summary.__dict__)
    d["seconds"] = round(d["seconds"], 2)
    return d
