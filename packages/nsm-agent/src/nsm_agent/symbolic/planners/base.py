"""The planner interface, its results and errors, and process handling.

Every planner answers ``solve(domain_file, problem_file, timeout, search)`` with a
:class:`Plan`, :class:`Unsolvable` or :class:`Timeout`; :func:`nsm_agent.symbolic.planners.plan`
turns the last two into :class:`UnsolvableProblemError` and :class:`PlannerTimeoutError`.
External planners run as subprocesses in their own process group, which is killed
when the time is up.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path


class PlannerError(RuntimeError):
    """Base class of the planners' errors."""


class PlannerNotFoundError(PlannerError):
    """The requested planner is not installed (the message says how to get it)."""


class PlannerFailedError(PlannerError):
    """The planner crashed or answered something this wrapper cannot read."""


class UnsolvableProblemError(PlannerError):
    """The planner proved that no plan reaches the goal."""


class PlannerTimeoutError(PlannerError):
    """The planner ran out of time."""


class InvalidPlanError(PlannerError):
    """A plan that does not reach the goal when simulated on the domain and problem."""


@dataclass(frozen=True)
class PlanStep:
    """One ground action, in the domain's (lower-case) spelling."""

    action: str
    args: tuple[str, ...]

    def __str__(self) -> str:
        return "(" + " ".join([self.action, *self.args]) + ")"


@dataclass(frozen=True)
class Plan:
    """A plan and how it was found (``search`` names the configuration)."""

    steps: tuple[PlanStep, ...]
    planner: str
    search: str
    optimal: bool
    seconds: float
    validated: bool = False
    notes: tuple[str, ...] = ()

    def __len__(self) -> int:
        return len(self.steps)

    def with_notes(self, *notes: str) -> Plan:
        return replace(self, notes=self.notes + notes)

    def describe(self) -> str:
        kind = "optimal" if self.optimal else "satisficing"
        return f"{len(self)} steps from {self.planner} ({self.search}, {kind}) in {self.seconds:.2f} s"


@dataclass(frozen=True)
class Unsolvable:
    planner: str
    search: str
    reason: str
    seconds: float


@dataclass(frozen=True)
class Timeout:
    planner: str
    search: str
    seconds: float


PlanResult = Plan | Unsolvable | Timeout


@dataclass(frozen=True)
class ProcessResult:
    returncode: int | None
    stdout: str
    stderr: str
    seconds: float
    timed_out: bool


def run_process(
    cmd: Sequence[str], timeout: float, cwd: Path | None = None, env: Mapping[str, str] | None = None
) -> ProcessResult:
    """Run ``cmd`` in a new process group; kill the whole group after ``timeout`` s."""
    start = time.monotonic()
    try:
        proc = subprocess.Popen(
            list(cmd),
            cwd=cwd,
            env=dict(env) if env is not None else None,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            text=True,
            start_new_session=True,
        )
    except FileNotFoundError as exc:
        raise PlannerNotFoundError(f"cannot run {cmd[0]}: {exc.strerror}") from exc
    except PermissionError as exc:
        raise PlannerNotFoundError(f"cannot run {cmd[0]}: {exc.strerror} (is it executable?)") from exc
    try:
        out, err = proc.communicate(timeout=max(0.01, timeout))
        return ProcessResult(proc.returncode, out, err, time.monotonic() - start, False)
    except subprocess.TimeoutExpired:
        _kill_group(proc)
        out, err = proc.communicate()
        return ProcessResult(None, out or "", err or "", time.monotonic() - start, True)
    except BaseException:
        _kill_group(proc)
        proc.communicate()
        raise


def _kill_group(proc: subprocess.Popen) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)


class Planner(ABC):
    """A planner behind the common interface."""

    name: str = "planner"

    @abstractmethod
    def available(self) -> bool:
        """Whether this planner can run here."""

    @abstractmethod
    def searches(self) -> dict[str, bool]:
        """The search configurations it offers, each mapped to whether it is optimal."""

    @property
    @abstractmethod
    def default_search(self) -> str:
        """The search used when none is given."""

    @abstractmethod
    def solve(self, domain_file: Path, problem_file: Path, timeout: float, search: str | None = None) -> PlanResult:
        """Plan for the problem; never runs longer than about ``timeout`` seconds."""

    def check_search(self, search: str | None) -> str:
        search = search or self.default_search
        if search not in self.searches():
            raise PlannerError(
                f"{self.name} has no search {search!r}; choose one of {sorted(self.searches())}"
            )
        return search


def parse_plan_lines(lines: Sequence[str]) -> tuple[PlanStep, ...]:
    """Steps from ``(action arg ...)`` lines (comments after ``;`` ignored), lower-cased."""
    steps = []
    for raw in lines:
        line = raw.split(";", 1)[0].strip()
        if not line:
            continue
        if not (line.startswith("(") and line.endswith(")")):
            raise PlannerFailedError(f"unreadable plan line {raw!r}")
        words = line[1:-1].split()
        if not words:
            raise PlannerFailedError(f"empty plan step {raw!r}")
        steps.append(PlanStep(words[0].lower(), tuple(w.lower() for w in words[1:])))
    return tuple(steps)
