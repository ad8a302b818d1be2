"""pyperplan, the pure-Python fallback planner (always installed with nsm-agent).

Run as ``python -m pyperplan -s SEARCH -H HEURISTIC DOMAIN PROBLEM`` in a subprocess, so
that a timeout can stop it; it writes the plan to ``PROBLEM.soln`` and says
``No solution could be found`` (exit code 0) when its search space is exhausted.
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

# search name -> (pyperplan -s, -H, optimal, complete)
SEARCHES: dict[str, tuple[str, str, bool, bool]] = {
    "bfs": ("bfs", "blind", True, True),
    "astar-lmcut": ("astar", "lmcut", True, True),
    "gbf-hff": ("gbf", "hff", False, True),
    "ehs-hff": ("ehs", "hff", False, False),
}


class Pyperplan(Planner):
    """pyperplan's command line in a subprocess."""

    name = "pyperplan"

    def available(self) -> bool:
        return importlib.util.find_spec("pyperplan") is not None

    def searches(self) -> dict[str, bool]:
        return {name: optimal for name, (_, _, optimal, _) in SEARCHES.items()}

    @property
    def default_search(self) -> str:
        return "bfs"

    def solve(self, domain_file: Path, problem_file: Path, timeout: float, search: str | None = None) -> PlanResult:
        if not self.available():
            raise PlannerNotFoundError("pyperplan is not installed: pip install pyperplan")
        search = self.check_search(search)
        algorithm, heuristic, optimal, complete = SEARCHES[search]
        solution = Path(str(problem_file) + ".soln")
        solution.unlink(missing_ok=True)
        cmd = [sys.executable, "-m", "pyperplan", "-l", "warning", "-s", algorithm, "-H", heuristic]
        proc = run_process([*cmd, str(domain_file), str(problem_file)], timeout, cwd=Path(problem_file).parent)
        if proc.timed_out:
            return Timeout(self.name, search, proc.seconds)
        output = proc.stdout + proc.stderr
        if proc.returncode == 0 and solution.is_file():
            steps = parse_plan_lines(solution.read_text().splitlines())
            return Plan(steps, self.name, search, optimal=optimal, seconds=proc.seconds)
        if proc.returncode == 0 and "no solution could be found" in output.lower():
            if not complete:
                raise PlannerFailedError(f"pyperplan's incomplete search {search} found no plan; try bfs")
            return Unsolvable(self.name, search, "search space exhausted", proc.seconds)
        if "ParseError" in output or "SemanticError" in output:
            raise PDDLError(f"pyperplan rejects the PDDL: {_last_line(output)}")
        raise PlannerFailedError(f"pyperplan exited with code {proc.returncode}: {_last_line(output)}")


def _last_line(text: str) -> str:
    lines = [line.strip() for line in text.strip().splitlines() if line.strip()]
    return lines[-1] if lines else "(no output)"
