"""Fast Downward, as bundled in the ``up-fast-downward`` wheel (``nsm-agent[fast-downward]``).

The wheel ships the driver script ``downward/fast-downward.py`` with a compiled search
binary and the ``fast_downward.translate`` package; it is run as a subprocess with this
interpreter (importing ``up_fast_downward`` itself would need unified-planning, which
nsm-agent does not use). Searches:

- ``blind``: A* with the blind heuristic, optimal; fastest where the state space is small;
- ``lmcut``: the ``seq-opt-lmcut`` alias, A* with LM-cut, optimal;
- ``lama-first``: the first plan of LAMA, satisficing, for large problems.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

from nsm_agent.symbolic.pddl_io import PDDLError
from nsm_agent.symbolic.planners.base import (
    Plan,
    Planner,
    PlannerFailedError,
    PlannerNotFoundError,
    PlanResult,
    Timeout,
    Unsolvable,
    parse_plan_lines,
    run_process,
)

# search name -> (driver arguments before the files, after the files, optimal)
SEARCHES: dict[str, tuple[list[str], list[str], bool]] = {
    "blind": ([], ["--search", "astar(blind())"], True),
    "lmcut": (["--alias", "seq-opt-lmcut"], [], True),
    "lama-first": (["--alias", "lama-first"], [], False),
}
# driver exit codes (driver/returncodes.py)
_UNSOLVABLE = {10: "the translator proved it unsolvable", 11: "search proved it unsolvable"}
_OUT_OF_RESOURCES = {20, 21, 22, 23, 24}
_INPUT_ERRORS = {31, 33, 36}


def find_driver() -> Path:
    """The bundled ``fast-downward.py`` (raises :class:`PlannerNotFoundError`)."""
    spec = importlib.util.find_spec("up_fast_downward")
    if spec is None or not spec.submodule_search_locations:
        raise PlannerNotFoundError(
            "Fast Downward is not installed: pip install 'nsm-agent[fast-downward]' (the up-fast-downward wheel)"
        )
    for root in spec.submodule_search_locations:
        driver = Path(root) / "downward" / "fast-downward.py"
        if driver.is_file():
            return driver
    raise PlannerNotFoundError("the up-fast-downward package has no downward/fast-downward.py")


class FastDownward(Planner):
    """Fast Downward's driver in a subprocess."""

    name = "fast-downward"

    def available(self) -> bool:
        try:
            find_driver()
        except PlannerNotFoundError:
            return False
        return importlib.util.find_spec("fast_downward") is not None

    def searches(self) -> dict[str, bool]:
        return {name: optimal for name, (_, _, optimal) in SEARCHES.items()}

    @property
    def default_search(self) -> str:
        return "blind"

    def solve(self, domain_file: Path, problem_file: Path, timeout: float, search: str | None = None) -> PlanResult:
        search = self.check_search(search)
        before, after, optimal = SEARCHES[search]
        workdir = Path(problem_file).parent
        plan_file = workdir / f"fd-{search}.plan"
        plan_file.unlink(missing_ok=True)
        cmd = [
            sys.executable,
            str(find_driver()),
            "--plan-file",
            str(plan_file),
            *before,
            str(domain_file),
            str(problem_file),
            *after,
        ]
        proc = run_process(cmd, timeout, cwd=workdir)
        if proc.timed_out:
            return Timeout(self.name, search, proc.seconds)
        code = proc.returncode
        if code in (0, 1, 2, 3) and plan_file.is_file():
            steps = parse_plan_lines(plan_file.read_text().splitlines())
            return Plan(steps, self.name, search, optimal=optimal, seconds=proc.seconds)
        if code in _UNSOLVABLE:
            return Unsolvable(self.name, search, _UNSOLVABLE[code], proc.seconds)
        if code == 12:
            return Unsolvable(self.name, search, "the search space was exhausted without a plan", proc.seconds)
        if code in _OUT_OF_RESOURCES:
            if code in (21, 23):
                return Timeout(self.name, search, proc.seconds)
            raise PlannerFailedError(f"Fast Downward ran out of memory (exit code {code})")
        if code in _INPUT_ERRORS:
            raise PDDLError(f"Fast Downward rejects the PDDL: {_error_line(proc.stdout + proc.stderr)}")
        raise PlannerFailedError(
            f"Fast Downward exited with code {code}: {_error_line(proc.stdout + proc.stderr)}"
        )


def _error_line(text: str) -> str:
    for line in text.splitlines():
        if "error" in line.lower():
            return line.strip()
    lines = [line.strip() for line in text.strip().splitlines()]
    return lines[-1] if lines else "(no output)"
