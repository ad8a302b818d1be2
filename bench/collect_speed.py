"""Collection speed: where a frame's time goes, and frames/s before and after the speed-ups.

Part 1 (profile): collects ``--episodes`` episodes of ``--preset`` (default nsm-100: its
first episodes, lossless PNG frames, labels) with ``--workers 1`` through
``hanoi_env.collect.runner.collect`` (the code behind ``hanoi-env collect``) as it is
configured now, timing each phase with ``time.perf_counter`` wrappers: the expert's
``act``, the env step (controller + physics) and, within it, the two camera renders; the
unrecorded reset and seeded arm start (and their renders); LeRobot's ``add_frame`` and,
within it, the PNG writes; ``save_episode`` (episode stats, data file with the images
embedded, metadata), ``finalize`` and the reopen after every episode; the node-transition
file. The same profile of the writer process alone in a ``--workers N`` collection (the
workers simulate, render and PNG-encode in their own processes, unprofiled).

Part 2 (baseline in the same run): the same episodes collected ``--repeats`` times each,
alternating, as ``before`` (the collection's earlier defaults, which are LeRobot's: PNG
level 6, or AV1 video (``libsvtav1``) for a video preset, LeRobot's episode statistics, a full
reopen after every episode, every step rendered; one process) and ``now``
(``hanoi-env collect``'s defaults: PNG level 1 or h264 video,
:class:`~hanoi_env.collect.speedups.Speedups` on) with ``--workers 1`` and ``N``;
frames/s from each collection's own clock, and whether the ``now`` datasets are
byte-identical (written to the same path, one after the other). With ``--baseline-tree
DIR`` (a checkout of an earlier commit: ``git worktree add DIR REV``) the ``before`` runs
are that code's own serial collection, in a child process, instead of today's code
configured as it was. The load average before and after is printed: on a shared machine the
figures are measured under contention.

    python bench/collect_speed.py --preset nsm-100 --episodes 4 --workers 2 --repeats 2 --write
    python bench/collect_speed.py --preset vla-300 --episodes 2 --workers 2 --repeats 2 --write
    python bench/collect_speed.py --preset vla-300 --episodes 2 --no-profile --baseline-tree /tmp/old
"""

from __future__ import annotations

import argparse
import datetime as dt
import functools
import hashlib
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace

from _benchmarks_md import append_to_benchmarks  # bench/ is on sys.path when run as a script

from hanoi_env.collect.presets import PRESETS
from hanoi_env.collect.runner import collect
from hanoi_env.collect.speedups import Speedups

# what each compared collection passes to collect(): the earlier defaults and today's
# (PNG level 6 and AV1 at crf 30 were LeRobot's defaults, and the collection's, before the speed-ups)
BEFORE = Speedups(exact_image_stats=False, light_reopen=False, skip_unrecorded_renders=False)
CONFIGS = {
    "before": {"png": {"png_level": 6, "speedups": BEFORE}, "video": {"vcodec": "libsvtav1", "speedups": BEFORE}},
    "now": {"png": {}, "video": {}},
}


def config(name: str, preset: str) -> dict:
    """What the ``name`` collection of ``preset`` passes to collect()."""
    return CONFIGS[name]["video" if PRESETS[preset].get("video", True) else "png"]

UNRECORDED = ("reset (unrecorded)", "arm start (unrecorded)")


class Phases:
    """Seconds and calls per phase, from wrappers patched onto the collection's code."""

    def __init__(self) -> None:
        self.seconds: defaultdict[str, float] = defaultdict(float)
        self.calls: Counter[str] = Counter()
        self.stack: list[str] = []
        self._undo: list[tuple[object, str, object]] = []

    def key(self, label: str) -> str:
        """``label``, marked unrecorded inside a reset or an arm start, and outside when it
        runs outside the phase it is listed under (``PARENT``)."""
        outer = next((s for s in self.stack if s in UNRECORDED), None)
        if outer and label not in UNRECORDED:
            return f"{label} [{outer.split()[0]}]"
        parent = PARENT.get(label)
        return f"{label} [outside]" if parent and parent not in self.stack else label

    def wrap(self, owner: object, name: str, label: str) -> None:
        original = getattr(owner, name)

        @functools.wraps(original)
        def timed(*args, **kwargs):
            key = self.key(label)
            self.stack.append(label)
            t0 = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                self.seconds[key] += time.perf_counter() - t0
                self.calls[key] += 1
                self.stack.pop()

        self._undo.append((owner, name, original))
        setattr(owner, name, timed)

    def restore(self) -> None:
        for owner, name, original in reversed(self._undo):
            setattr(owner, name, original)
        self._undo.clear()


def instrument(phases: Phases) -> None:
    """Patch the timers onto the env, expert, writer and LeRobot."""
    import lerobot.datasets.lerobot_dataset as lds

    from hanoi_env.collect import frame_stats, runner, writer
    from hanoi_env.collect.node_transitions import NodeTransitionBuilder
    from hanoi_env.env import HanoiRobosuiteEnv
    from hanoi_env.expert import ScriptedExpert
    from hanoi_env.rendering import CameraRenderer

    for owner, name, label in [
        (HanoiRobosuiteEnv, "reset", "reset (unrecorded)"),
        (runner, "_move_arm_to_random_start", "arm start (unrecorded)"),
        (ScriptedExpert, "act", "expert act"),
        (HanoiRobosuiteEnv, "step", "env step"),
        (CameraRenderer, "render", "camera render"),
        (writer.DatasetWriter, "add_built_frame", "add_frame"),
        (lds, "write_image", "PNG write"),
        (writer.DatasetWriter, "save_episode", "save + reopen"),
        (lds, "compute_episode_stats", "episode stats"),
        (frame_stats, "compute_episode_stats", "episode stats"),
        (lds.LeRobotDataset, "_save_episode_data", "data file (embed images, parquet)"),
        (lds.LeRobotDatasetMetadata, "save_episode", "metadata (stats, info)"),
        (lds.LeRobotDataset, "finalize", "finalize"),
        (lds.LeRobotDataset, "__init__", "reopen"),
        (NodeTransitionBuilder, "write", "node transitions"),
    ]:
        phases.wrap(owner, name, label)


# (row label, phase key, parent row it is part of)
ROWS = [
    ("expert act", "expert act", None),
    ("env step (controller + physics + renders)", "env step", None),
    ("  two camera renders", "camera render", "env step"),
    ("  controller + physics (the rest)", None, "env step"),
    ("LeRobot add_frame", "add_frame", None),
    ("  PNG writes (2 per frame)", "PNG write", "add_frame"),
    ("reset (unrecorded)", "reset (unrecorded)", None),
    ("  its camera renders", "camera render [reset]", "reset (unrecorded)"),
    ("arm start (unrecorded steps)", "arm start (unrecorded)", None),
    ("  their camera renders", "camera render [arm]", "arm start (unrecorded)"),
    ("save_episode + finalize + reopen", "save + reopen", None),
    ("  episode stats", "episode stats", "save + reopen"),
    ("  data file (embed PNGs, parquet)", "data file (embed images, parquet)", "save + reopen"),
    ("  metadata (stats, info)", "metadata (stats, info)", "save + reopen"),
    ("  finalize", "finalize", "save + reopen"),
    ("  reopen the dataset", "reopen", "save + reopen"),
    ("  the rest (video: encoding, in 2 processes waited for)", None, "save + reopen"),
    ("node-transition file", "node transitions", None),
]
TOP = [key for _, key, parent in ROWS if parent is None]
PARENT = {key: parent for _, key, parent in ROWS if key is not None and parent is not None and "[" not in key}


def profile(preset: str, episodes: int, workers: int = 1) -> tuple[list[tuple[str, float, int]], float, int]:
    """Per-phase seconds in this process for one collection: rows, wall seconds, frames.

    With ``workers`` > 1 only the writer's phases are here (the workers simulate, render
    and PNG-encode in their own processes)."""
    phases = Phases()
    instrument(phases)
    tmp = Path(tempfile.mkdtemp(prefix="collect-profile-"))
    try:
        t0 = time.perf_counter()
        summary = collect(tmp / "ds", preset, episodes, seed=0, workers=workers, progress=False)
        wall = time.perf_counter() - t0
    finally:
        phases.restore()
        shutil.rmtree(tmp, ignore_errors=True)
    rows = []
    for label, key, parent in ROWS:
        if key is None:  # the parent's time less its measured parts
            parts = [k for _, k, p in ROWS if p == parent and k is not None]
            seconds = phases.seconds[parent] - sum(phases.seconds[k] for k in parts)
            calls = phases.calls[parent]
        else:
            seconds, calls = phases.seconds[key], phases.calls[key]
        rows.append((label, seconds, calls))
    other = wall - sum(phases.seconds[k] for k in TOP)
    rows.append(("other (set-up, env build, records; parallel: waiting for workers)", other, 0))
    return rows, wall, summary.frames


def tree_hash(root: Path) -> str:
    """One hash over every path and file's bytes under ``root``."""
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        h.update(str(p.relative_to(root)).encode())
        if p.is_file():
            h.update(hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()


def cpu_seconds() -> float:
    """CPU time of this process and its waited-for children (the pool's workers), user + system."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


# a serial collection by another checkout's hanoi-env (--baseline-tree), in a child process
BASELINE_SCRIPT = """
import json, sys
from hanoi_env.collect.runner import collect
s = collect(sys.argv[1], sys.argv[2], int(sys.argv[3]), seed=0, overwrite=True, progress=False)
print(json.dumps({"saved": s.saved, "frames": s.frames, "seconds": s.seconds, "module": collect.__module__}))
"""


def baseline_collect(tree: Path, out: Path, preset: str, episodes: int) -> SimpleNamespace:
    """A serial collection by the hanoi-env of the checkout at ``tree`` (its own defaults)."""
    src = tree / "packages" / "hanoi-env" / "src"
    if not (src / "hanoi_env").is_dir():
        raise SystemExit(f"--baseline-tree {tree}: no packages/hanoi-env/src/hanoi_env there")
    env = {**os.environ, "PYTHONPATH": str(src)}
    r = subprocess.run([sys.executable, "-c", BASELINE_SCRIPT, str(out), preset, str(episodes)], env=env,
                       capture_output=True, text=True, check=False)
    if r.returncode != 0:
        raise SystemExit(f"the baseline collection failed: {r.stderr[-2000:]}")
    return SimpleNamespace(**json.loads(r.stdout.strip().splitlines()[-1]))


def throughput(preset: str, episodes: int, runs: list[tuple[str, int]],
               baseline_tree: Path | None = None) -> tuple[list[tuple], bool]:
    """(config, workers, episodes, frames, seconds, CPU seconds) per collection, in ``runs``'
    order, and whether all ``now`` collections are byte-identical. With ``baseline_tree``,
    ``before`` runs that checkout's code with its defaults instead of today's code configured
    as it was."""
    rows, hashes = [], set()
    out = Path(tempfile.mkdtemp(prefix="collect-speed-")) / "ds"
    try:
        for name, n in runs:
            cpu = cpu_seconds()
            if name == "before" and baseline_tree is not None:
                s = baseline_collect(baseline_tree, out, preset, episodes)
            else:
                s = collect(out, preset, episodes, seed=0, workers=n, overwrite=True, progress=False,
                            **config(name, preset))
            rows.append((name, n, s.saved, s.frames, s.seconds, cpu_seconds() - cpu))
            if name == "now":
                hashes.add(tree_hash(out))
            print(f"  {name} --workers {n}: {s.frames / s.seconds:.1f} frames/s", flush=True)
    finally:
        shutil.rmtree(out.parent, ignore_errors=True)
    return rows, len(hashes) == 1


def video_words(preset: str) -> str:
    """How ``preset``'s `now` collection stores its camera frames."""
    from hanoi_env.collect.codecs import DEFAULT_VIDEO_ENCODING
    from hanoi_env.collect.writer import DEFAULT_PNG_LEVEL

    if PRESETS[preset].get("video", True):
        return f"video, {DEFAULT_VIDEO_ENCODING.describe()}"
    return f"PNG frames, level {DEFAULT_PNG_LEVEL}"


def _timed(label: str, fn: Callable[[], object]) -> object:
    t0 = time.perf_counter()
    result = fn()
    print(f"{label}: {time.perf_counter() - t0:.0f} s", flush=True)
    return result


def _command(args: argparse.Namespace) -> str:
    extra = (f" --baseline-tree {args.baseline_tree}" if args.baseline_tree else "") + \
        (" --no-profile" if args.no_profile else "")
    return (f"python bench/collect_speed.py --preset {args.preset} --episodes {args.episodes} "
            f"--workers {args.workers} --repeats {args.repeats}{extra} --write")


def _profile_lines(args: argparse.Namespace, prof, prof_n) -> list[str]:
    rows, wall, frames = prof
    rows_n, wall_n, _ = prof_n
    lines = [
        f"Profile of `now` ({frames} recorded frames, timers on): the serial collection ({wall:.1f} s, "
        f"{frames / wall:.1f} frames/s), and the writer process of a --workers {args.workers} collection "
        f"({wall_n:.1f} s; its workers simulate, render and encode elsewhere):",
        "",
        "| phase | calls | serial: seconds | ms per recorded frame | share of wall time "
        f"| --workers {args.workers}, writer: seconds | ms per recorded frame |",
        "|---|---|---|---|---|---|---|",
    ]
    for (label, seconds, calls), (_, seconds_n, _) in zip(rows, rows_n, strict=True):
        lines.append(f"| {label} | {calls or ''} | {seconds:.1f} | {1000 * seconds / frames:.1f} | "
                     f"{100 * seconds / wall:.0f} % | {seconds_n:.1f} | {1000 * seconds_n / frames:.1f} |")
    return [*lines, ""]


def report(args: argparse.Namespace, prof, prof_n, speed, loads: tuple[str, str]) -> str:
    """The Markdown section (the profile, if run, and the before/now table)."""
    (runs, identical) = speed
    fps: dict[tuple[str, int], list[float]] = {}
    for name, n, _, f, sec, _ in runs:
        fps.setdefault((name, n), []).append(f / sec)
    base_fps = statistics.median(fps[("before", 1)])
    is_video = PRESETS[args.preset].get("video", True)
    if args.baseline_tree is not None:
        before = f"the hanoi-env of the checkout {args.baseline_tree}, with its own defaults"
    else:
        before = (f"{'AV1 video' if is_video else 'PNG level 6'}, LeRobot's statistics, full reopens, every step "
                  "rendered")
    lines = [
        f"### Collection: where a frame's time goes, before and after ({dt.date.today().isoformat()})",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores (a VM), no GPU, Mesa EGL software rendering. "
        f"Command: `{_command(args)}` (the preset's first {args.episodes} episodes, seed 0, "
        f"{video_words(args.preset)}). Load average (1 min) {loads[0]} before and {loads[1]} after.",
        "",
        *(_profile_lines(args, prof, prof_n) if prof is not None else []),
        f"The same episodes collected {args.repeats} times per configuration, alternating, in this run "
        f"(`before`: {before}; `now`: the defaults; "
        f"the `now` datasets {'byte-identical' if identical else 'NOT byte-identical'}); speed-up against the "
        "median of the `before` runs:",
        "",
        "| run | configuration | --workers | episodes | frames | seconds | frames/s | speed-up "
        "| CPU seconds (all processes) | CPU ms per frame | cores busy |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for i, (name, n, saved, frames_n, seconds, cpu) in enumerate(runs, 1):
        rate = frames_n / seconds
        lines.append(f"| {i} | {name} | {n} | {saved} | {frames_n} | {seconds:.1f} | {rate:.1f} | "
                     f"{rate / base_fps:.2f}x | {cpu:.1f} | {1000 * cpu / frames_n:.0f} | {cpu / seconds:.2f} |")
    medians = ", ".join(f"{name} --workers {n}: {statistics.median(v):.1f} ({statistics.median(v) / base_fps:.2f}x)"
                        for (name, n), v in fps.items())
    lines += ["", f"Median frames/s: {medians}."]
    return "\n".join(lines) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", choices=sorted(PRESETS), default="nsm-100")
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--workers", type=int, default=2, help="the parallel collection's workers")
    p.add_argument("--repeats", type=int, default=2, help="collections per configuration, alternating")
    p.add_argument("--baseline-tree", type=Path, default=None,
                   help="a checkout of an earlier commit (git worktree add DIR REV): `before` runs its "
                        "hanoi-env, serially, with its defaults")
    p.add_argument("--no-profile", action="store_true", help="only the before/now collections")
    p.add_argument("--write", action="store_true", help="append the section to docs/BENCHMARKS.md")
    args = p.parse_args()
    load_before = f"{os.getloadavg()[0]:.1f}"
    if args.no_profile:
        prof = prof_n = None
    else:
        prof = _timed("profile, serial", lambda: profile(args.preset, args.episodes))
        prof_n = _timed("profile, parallel", lambda: profile(args.preset, args.episodes, args.workers))
    order = [("before", 1), ("now", 1), ("now", args.workers)] * args.repeats
    speed = _timed("throughput", lambda: throughput(args.preset, args.episodes, order, args.baseline_tree))
    text = report(args, prof, prof_n, speed, (load_before, f"{os.getloadavg()[0]:.1f}"))
    print(text)
    if args.write:
        append_to_benchmarks(text)


if __name__ == "__main__":
    main()
