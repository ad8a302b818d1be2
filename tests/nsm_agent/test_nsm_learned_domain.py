"""learn_domain end to end on an nsm-50-like file: the acceptance check, files, bad input."""

from __future__ import annotations

import json
import time
from pathlib import Path

import nsm_hanoi_world as world
import pytest

from nsm_agent.symbolic.graph import GraphFormatError
from nsm_agent.symbolic.learned_domain import LearnedDomain, learn_domain
from nsm_agent.symbolic.learner.search import LearnerConfig, NoModelError
from nsm_agent.symbolic.planners import PLANNERS, installed_planners, plan

OPTIMAL_LENGTH = {3: 7, 4: 15, 5: 31}


def test_learns_on_three_blocks_after_two_blocks_fail(learned: LearnedDomain) -> None:
    r = learned.report
    assert r.training_size == (27, 78, 6)
    assert r.fallbacks and "rejected" in r.fallbacks[0] and "(9 nodes, 24 edges" in r.fallbacks[0]
    assert r.optimal
    assert {c.name for c in r.checks} >= {"demonstrations", "feasible/blocks-1-2", "feasible/blocks-2-3-4"}
    assert all(v == 1.0 for v in r.grounding_accuracy.values())
    assert r.timings["total_seconds"] < 120
    [move] = learned.domain.actions
    assert move.arity == 3 and len(learned.domain.predicates) == 2


def test_output_files(learned_dir: Path, learned: LearnedDomain) -> None:
    assert sorted(p.name for p in learned_dir.iterdir()) == sorted(
        ["domain.pddl", "domain.json", "grounding.json", "learning.json", "report.md"]
    )
    report = (learned_dir / "report.md").read_text()
    assert "holds exactly when" in report and "## Verification" in report and "proven simplest" in report
    timing = json.loads((learned_dir / "learning.json").read_text())["timings"]
    assert timing["total_seconds"] > 0 and any(k.startswith("learn_seconds[") for k in timing)
    assert (learned_dir / "domain.pddl").read_text() == learned.domain_pddl
    again = LearnedDomain.load(learned_dir)
    assert again.domain == learned.domain
    state = world.tower_objects(4, 1)
    assert again.ground_state(state) == learned.ground_state(state)


SEARCHES = [(p, s) for p in ("fast-downward", "pyperplan") for s in PLANNERS[p]().searches() if s != "ehs-hff"]


@pytest.mark.parametrize(("planner", "search"), SEARCHES)
def test_acceptance_standard_towers(learned: LearnedDomain, planner: str, search: str) -> None:
    """Plans for the 3-, 4-, 5-block towers grounded from poses: valid, optimal where promised."""
    if planner not in installed_planners():
        pytest.skip(f"{planner} is not installed")
    lengths = {}
    for n in (3, 4, 5):
        problem = learned.problem_from_poses(world.tower_objects(n, 0), world.tower_objects(n, 2), name=f"tower{n}")
        result = plan(learned.domain_pddl, problem, planner=planner, search=search, timeout=120)
        assert result.validated
        lengths[n] = len(result)
        if result.optimal:
            assert len(result) == OPTIMAL_LENGTH[n]
        else:
            assert len(result) >= OPTIMAL_LENGTH[n]
    print(f"{planner} {search}: plan lengths {lengths}")


def test_plan_steps_map_onto_real_pick_and_place(learned: LearnedDomain) -> None:
    """Executed in the world by the learned roles, the optimal 4-block plan obeys Hanoi."""
    n = 4
    problem = learned.problem_from_poses(world.tower_objects(n, 0), world.tower_objects(n, 2))
    result = plan(learned.domain_pddl, problem)
    config = [list(s) for s in world.tower(range(1, n + 1), 0)]
    area = {name: i for i, name in enumerate(world.AREAS)}

    def stack_of(obj: str) -> int:
        if obj in area:
            return area[obj]
        return next(i for i, s in enumerate(config) if int(obj.removeprefix("block")) in s)

    for step in result.steps:
        objs = learned.step_objects(step)
        block = int(objs.moved.removeprefix("block"))
        src, dst = stack_of(objs.moved), stack_of(objs.onto)
        assert config[src][-1] == block  # it is the top block
        below = f"block{config[src][-2]}" if len(config[src]) > 1 else world.AREAS[src]
        assert objs.source == below
        top = f"block{config[dst][-1]}" if config[dst] else world.AREAS[dst]
        assert objs.onto == top and (not config[dst] or config[dst][-1] > block)
        config[dst].append(config[src].pop())
    assert config == [list(s) for s in world.tower(range(1, n + 1), 2)]


def test_graph_no_model_explains_is_reported_with_limits(nsm_file: Path) -> None:
    with pytest.raises(NoModelError) as err:
        learn_domain(nsm_file, config=LearnerConfig(max_predicates=1))
    text = str(err.value)
    assert "no domain within the search limits explains" in text
    assert "feasible/blocks-1-2: objects=5 fluents=1 statics=0 action_arity<=3: unsat" in text
    assert "feasible/blocks-1-2-3: objects=6 fluents=1 statics=0 action_arity<=3: unsat" in text


def test_time_limit_stops_learning(nsm_file: Path) -> None:
    start = time.monotonic()
    with pytest.raises(NoModelError, match="time limit ran out"):
        learn_domain(nsm_file, time_limit=0.5)
    assert time.monotonic() - start < 10


def test_file_without_feasible_graphs(tmp_path: Path) -> None:
    data = world.node_transition_file(seed=1, n_demos=5)
    data["graphs"] = [g for g in data["graphs"] if g["kind"] == "demonstrations"]
    path = world.write(data, tmp_path / "demos_only.json")
    with pytest.raises(GraphFormatError, match="no 'feasible' graph"):
        learn_domain(path)
