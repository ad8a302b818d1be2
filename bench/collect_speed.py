"""Collection speed (frames/s, both 256x256 cameras, video encoding) per preset.

Collects ``--episodes`` episodes of each preset into a temporary directory through
``hanoi_env.collect.runner.collect`` (the code behind ``hanoi-env collect``), and
extrapolates the time of the full preset from the measured seconds per episode (marked
as an extrapolation). ``--full nsm-50`` also collects that whole preset once into
``--full-out`` and reports its real time and size.

    python bench/collect_speed.py --episodes 3 --full nsm-50 --full-out data/nsm-50 --write
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import shutil
import subprocess
import tempfile
from pathlib import Path

from _benchmarks_md import append_to_benchmarks  # bench/ is on sys.path when run as a script

from hanoi_env.collect.presets import PRESETS
from hanoi_env.collect.runner import collect


def _du(path: Path) -> str:
    out = subprocess.run(["du", "-sh", str(path)], capture_output=True, text=True).stdout.split()
    return out[0] if out else "?"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--full", choices=sorted(PRESETS), default=None)
    p.add_argument("--full-out", type=Path, default=Path("data/nsm-50"))
    p.add_argument("--write", action="store_true")
    args = p.parse_args()
    rows = []
    for preset in ("nsm-50", "vla-300"):
        tmp = Path(tempfile.mkdtemp(prefix=f"collect-{preset}-"))
        s = collect(tmp / "ds", preset, episodes=args.episodes, seed=0, progress=True)
        fps = s.frames / s.seconds
        full = PRESETS[preset]["episodes"]
        rows.append((preset, s.saved, s.frames, s.seconds, fps, full * s.seconds / max(1, s.saved)))
        shutil.rmtree(tmp)
    full_line = ""
    if args.full:
        s = collect(args.full_out, args.full, seed=0, overwrite=True, progress=True)
        full_line = (f"Full `{args.full}` collected once into `{args.full_out}`: {s.saved} episodes saved, {s.failed} "
                     f"failed attempts discarded, {s.frames} frames, {s.seconds / 60:.1f} min, {_du(args.full_out)} on disk.")
    lines = [
        f"### Collection speed ({dt.date.today().isoformat()})",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, no GPU, Mesa EGL (shared with other work during the run). "
        f"Command: `python bench/collect_speed.py --episodes {args.episodes}"
        + (f" --full {args.full} --full-out {args.full_out}" if args.full else "") + " --write`. Both cameras 256x256, "
        "video encoding (lerobot's default AV1), one episode per crash-safe checkpoint.",
        "",
        "| preset | episodes measured | frames | seconds | frames/s | full preset (extrapolated) |",
        "|---|---|---|---|---|---|",
    ]
    for preset, n, frames, sec, fps, full_s in rows:
        lines.append(f"| {preset} | {n} | {frames} | {sec:.1f} | {fps:.1f} | {full_s / 3600:.2f} h |")
    lines += ["", full_line, ""] if full_line else [""]
    text = "\n".join(lines)
    print(text)
    if args.write:
        append_to_benchmarks(text)


if __name__ == "__main__":
    main()
