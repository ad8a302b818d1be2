"""Whether the NSM agent plays the same episodes as the committed results (a refactor's check).

Runs the installed NSM agent (default configuration, shipped model) on the first
``--episodes`` episodes of each setting with ``hanoi-bench run`` and compares every episode
with the committed row of the same seed in ``--baseline`` (``docs/results`` by default): success,
steps, sub-tasks, termination, and the agent's plans and events. Prints a markdown table;
exits 1 when any episode differs. Durations are not compared (they depend on the machine).

    MUJOCO_GL=egl python bench/nsm_equivalence.py [--settings hanoi3,hanoi4] [--episodes 10]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

COMPARED = ("success", "steps", "subtasks_completed", "termination")


def episodes(path: Path) -> dict[int, dict]:
    """Episode rows of a results file by seed."""
    rows = (json.loads(line) for line in path.read_text().splitlines() if line.strip())
    return {r["seed"]: r for r in rows if r.get("type") == "episode"}


def differences(a: dict, b: dict) -> list[str]:
    """The compared fields in which two rows of one seed differ."""
    out = [k for k in COMPARED if a.get(k) != b.get(k)]
    for k in ("plans", "events"):
        if (a.get("agent_record") or {}).get(k) != (b.get("agent_record") or {}).get(k):
            out.append(k)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--settings", default="hanoi3,hanoi4")
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--baseline", type=Path, default=Path("docs/results"))
    ap.add_argument("--out", type=Path, default=None, help="keep the new rows here (default: a temporary folder)")
    args = ap.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="nsm-equivalence-"))
    bench = Path(sys.executable).with_name("hanoi-bench")
    print("| setting | episodes | identical | differing (seed: fields) |\n|---|---|---|---|")
    failed = False
    for setting in args.settings.split(","):
        baseline = episodes(args.baseline / f"nsm_{setting}.jsonl")
        run = subprocess.run([str(bench), "run", "--agent", "nsm", "--setting", setting, "--episodes",
                              str(args.episodes), "--out", str(out), "--workers", str(args.workers), "--protocol",
                              "paper", "--resume", "--no-bars", "--no-energy", "--idle-seconds", "0"],
                             capture_output=True, text=True)
        if run.returncode != 0:
            sys.exit(f"hanoi-bench run failed ({run.returncode}):\n{run.stderr}")
        new = episodes(out / f"nsm_{setting}.jsonl")
        seeds = sorted(set(new) & set(baseline))
        differing = {s: differences(baseline[s], new[s]) for s in seeds}
        differing = {s: d for s, d in differing.items() if d}
        failed |= bool(differing) or len(seeds) < args.episodes
        shown = "; ".join(f"{s}: {', '.join(d)}" for s, d in differing.items()) or "none"
        print(f"| {setting} | {len(seeds)} | {len(seeds) - len(differing)} | {shown} |")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
