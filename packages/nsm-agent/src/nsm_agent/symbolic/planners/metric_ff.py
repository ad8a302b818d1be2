"""Metric-FF, the paper's planner, as a user-supplied binary.

Metric-FF is GPL C code distributed as source only; build it and point
``NSM_AGENT_FF`` at the binary, or put an ``ff`` (or ``metric-ff``) executable on
``PATH``. It runs as ``ff -o DOMAIN -f PROBLEM -s MODE`` and reports in text, mostly
with exit code 0, so its output is parsed:

- ``ff: found legal plan as follows`` then ``step    0: MOVE A B C`` and
  ``        1: ...`` lines, upper case;
- ``ff: goal can be simplified to TRUE. The empty plan solves it`` (exit code 1);
- ``ff: goal can be simplified to FALSE. No plan will solve it``;
- ``problem proven unsolvable`` (exit code 0);
- syntax errors in either file;
- ``increase MAX_PLAN_LENGTH!`` when the build's plan-length cap (500 by default) is hit.
"""

from __future__ import annotations

import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

from nsm_agent.symbolic.pddl_io import PDDLError
from nsm_agent.symbolic.planners.base import (
    Plan,
    Planner,
    PlannerFailedError,
    PlannerNotFoundError,
    PlanResult,
    PlanStep,
    Timeout,
    Unsolvable,
    run_process,
)

ENV_VAR = "NSM_AGENT_FF"
NAMES = ("ff", "metric-ff", "Metric-FF")
# -s modes of Metric-FF 2.1; none is guaranteed to give a shortest plan.
SEARCH_MODES = {
    "0": "enforced hill-climbing with helpful actions, then best-first search",
    "1": "best-first search",
    "2": "best-first search with helpful actions",
    "3": "weighted A*",
    "4": "A*-epsilon",
    "5": "enforced hill-climbing, then A*-epsilon",
}
_STEP = re.compile(r"^\s*(?:step\s+)?(\d+)\s*:\s*(\S.*?)\s*$", re.IGNORECASE)
_SYNTAX = re.compile(r"syntax error|undeclared|unknown (?:predicate|type|constant)|not defined", re.IGNORECASE)


@dataclass(frozen=True)
class FFOutcome:
    """What one Metric-FF transcript says: steps, or why there are none."""

    steps: tuple[PlanStep, ...] | None
    unsolvable: str | None = None


def find_binary() -> Path:
    """The Metric-FF executable (raises :class:`PlannerNotFoundError` saying how to supply it)."""
    configured = os.environ.get(ENV_VAR)
    if configured:
        path = Path(configured).expanduser()
        if path.is_file() and os.access(path, os.X_OK):
            return path
        raise PlannerNotFoundError(f"{ENV_VAR}={configured} is not an executable file")
    for name in NAMES:
        found = shutil.which(name)
        if found:
            return Path(found)
    raise PlannerNotFoundError(
        "Metric-FF not found: build it from https://fai.cs.uni-saarland.de/hoffmann/metric-ff.html "
        f"and set {ENV_VAR}=/path/to/ff, or put an executable named 'ff' on PATH"
    )


def parse_ff_output(stdout: str, returncode: int | None) -> FFOutcome:
    """Read a Metric-FF transcript (raises on syntax errors and unreadable output)."""
    text = stdout
    lower = text.lower()
    if "goal can be simplified to true" in lower:
        return FFOutcome(steps=())
    if "goal can be simplified to false" in lower:
        return FFOutcome(steps=None, unsolvable="the goal simplifies to FALSE")
    if "problem proven unsolvable" in lower:
        return FFOutcome(steps=None, unsolvable="problem proven unsolvable")
    if "increase max_plan_length" in lower:
        raise PlannerFailedError(
            "Metric-FF hit its build's plan-length cap (MAX_PLAN_LENGTH in ff.h, 500 by default): "
            "rebuild it with a larger cap or use another planner"
        )
    marker = "found legal plan as follows"
    if marker in lower:
        steps = []
        for line in text[lower.index(marker) + len(marker) :].splitlines():
            if not line.strip():
                if steps:
                    break
                continue
            m = _STEP.match(line)
            if not m:
                break
            words = m.group(2).split()
            if words[0].upper() == "REACH-GOAL":
                continue
            steps.append((int(m.group(1)), PlanStep(words[0].lower(), tuple(w.lower() for w in words[1:]))))
        if [i for i, _ in steps] != list(range(len(steps))):
            raise PlannerFailedError("Metric-FF's plan steps are not numbered 0, 1, 2, ...")
        return FFOutcome(steps=tuple(s for _, s in steps))
    for line in text.splitlines():
        if _SYNTAX.search(line):
            raise PDDLError(f"Metric-FF rejects the PDDL: {line.strip()}")
    tail = " | ".join(line.strip() for line in text.strip().splitlines()[-3:])
    raise PlannerFailedError(f"Metric-FF exited with code {returncode} without a plan: {tail or '(no output)'}")


class MetricFF(Planner):
    """Metric-FF through its command line."""

    name = "metric-ff"

    def __init__(self, binary: str | Path | None = None):
        self._binary = Path(binary) if binary is not None else None

    def binary(self) -> Path:
        return self._binary if self._binary is not None else find_binary()

    def available(self) -> bool:
        try:
            self.binary()
        except PlannerNotFoundError:
            return False
        return True

    def searches(self) -> dict[str, bool]:
        return dict.fromkeys(SEARCH_MODES, False)

    @property
    def default_search(self) -> str:
        return "0"

    def solve(self, domain_file: Path, problem_file: Path, timeout: float, search: str | None = None) -> PlanResult:
        mode = self.check_search(search)
        label = f"-s {mode}"
        cmd = [str(self.binary()), "-o", str(domain_file), "-f", str(problem_file), "-s", mode]
        proc = run_process(cmd, timeout, cwd=Path(problem_file).parent)
        if proc.timed_out:
            return Timeout(self.name, label, proc.seconds)
        outcome = parse_ff_output(proc.stdout + "\n" + proc.stderr, proc.returncode)
        if outcome.steps is None:
            return Unsolvable(self.name, label, outcome.unsolvable or "no plan", proc.seconds)
        return Plan(outcome.steps, self.name, label, optimal=False, seconds=proc.seconds)
