"""Longer checks (``pytest -m slow``): large towers, and a real nsm-50 collection if present."""

from __future__ import annotations

import os
from pathlib import Path

import nsm_hanoi_world as world
import pytest

from nsm_agent.cli import main
from nsm_agent.symbolic.learned_domain import LearnedDomain
from nsm_agent.symbolic.planners import PLANNERS, installed_planners, plan

pytestmark = pytest.mark.slow

_ROOT = Path(__file__).resolve().parents[2]
_CANDIDATES = [_ROOT / "data" / "nsm-50" / "node_transitions.json",
               _ROOT / "tests" / "fixtures" / "nsm-50" / "node_transitions.json"]  # committed copy
REAL_FILE = Path(
    os.environ.get("NSM_AGENT_NODE_TRANSITIONS", next((p for p in _CANDIDATES if p.is_file()), _CANDIDATES[0]))
)


def test_default_planner_gives_optimal_plans_up_to_ten_blocks(learned: LearnedDomain) -> None:
    for n in range(6, 11):
        problem = learned.problem_from_poses(world.tower_objects(n, 0), world.tower_objects(n, 2))
        result = plan(learned.domain_pddl, problem, timeout=120)
        assert result.optimal and len(result) == 2**n - 1, result.describe()


@pytest.mark.skipif(
    not REAL_FILE.is_file(),
    reason=(f"no real collection at {REAL_FILE}: run `hanoi-env collect --preset nsm-50` "
            "or set NSM_AGENT_NODE_TRANSITIONS"),
)
def test_real_nsm50_collection_acceptance(tmp_path: Path) -> None:
    """The issue's acceptance check on a real collection's node-transition file."""
    assert main(["learn-domain", "--graph", str(REAL_FILE), "--out", str(tmp_path)]) == 0
    learned = LearnedDomain.load(tmp_path)
    assert learned.report.timings["total_seconds"] < 600
    for name in installed_planners():
        if name == "metric-ff":
            continue  # covered by test_nsm_metric_ff when a binary is present
        for search, optimal in PLANNERS[name]().searches().items():
            if search == "ehs-hff":
                continue  # incomplete search
            for n, best in ((3, 7), (4, 15), (5, 31)):
                problem = learned.problem_from_poses(world.tower_objects(n, 0), world.tower_objects(n, 2))
                result = plan(learned.domain_pddl, problem, planner=name, search=search, timeout=300)
                assert result.validated
                assert len(result) == best if optimal else len(result) >= best
