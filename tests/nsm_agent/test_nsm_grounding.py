"""Grounding: object poses to the facts of the learned domain."""

from __future__ import annotations

import nsm_hanoi_world as world
import numpy as np
import pytest
from sklearn.tree import DecisionTreeClassifier

from nsm_agent.symbolic.graph import TransitionGraph
from nsm_agent.symbolic.grounding import GroundingError, Tree
from nsm_agent.symbolic.learned_domain import LearnedDomain


@pytest.mark.parametrize("graph", ["graph4", "graph5"])
def test_grounded_facts_equal_the_verifiers_valuation(learned: LearnedDomain, graph: str, request) -> None:
    g: TransitionGraph = request.getfixturevalue(graph)
    valuation = learned.verify(g)
    wrong = [n.id for n in g.nodes if learned.ground_state(n.objects) != valuation.state(n.index)]
    assert wrong == [], f"{len(wrong)} of {len(g.nodes)} states grounded differently, e.g. {wrong[:3]}"


def test_grounding_tolerates_recorded_pose_noise(learned: LearnedDomain, graph4: TransitionGraph) -> None:
    """Demonstration-like noise (1 cm per stack) does not change the facts."""
    valuation = learned.verify(graph4)
    rng = np.random.default_rng(7)
    by_id = {world.node_id(c, (1, 2, 3, 4)): c for c in world.all_configs((1, 2, 3, 4))}
    for n in graph4.nodes[::5]:
        noisy = world.object_poses(by_id[n.id], rng)
        assert learned.ground_state(noisy) == valuation.state(n.index)


def test_goal_holds_fluents_only(learned: LearnedDomain) -> None:
    fluents = {p.name for p in learned.domain.fluents}
    goal = learned.ground_goal(world.tower_objects(3, 2))
    assert goal and {f[0] for f in goal} <= fluents
    assert goal < learned.ground_state(world.tower_objects(3, 2))


def test_bad_object_descriptions(learned: LearnedDomain) -> None:
    with pytest.raises(GroundingError, match="no objects given"):
        learned.ground_state({})
    with pytest.raises(GroundingError, match="'block1': needs kind, position"):
        learned.ground_state({"block1": {"kind": "block", "position": [0, 0]}})
    with pytest.raises(GroundingError, match="kind must be block/area"):
        learned.ground_state({"block1": {"kind": "peg", "position": [0, 0, 0], "half_size": [1, 1, 1]}})
    with pytest.raises(GroundingError, match="the goal names other objects"):
        learned.problem_from_poses(world.tower_objects(3), world.tower_objects(4, 2))


def test_exported_tree_predicts_like_sklearn() -> None:
    rng = np.random.default_rng(0)
    X = rng.normal(size=(400, 5))
    y = (X[:, 0] > 0.3) ^ (X[:, 2] * X[:, 4] > 0)
    ours = Tree.fit(X, y)
    theirs = DecisionTreeClassifier(random_state=0).fit(X.astype(np.float32), y)
    test = rng.normal(size=(400, 5))
    assert (ours.predict(test) == theirs.predict(test.astype(np.float32))).all()
    assert (Tree.from_json(ours.to_json()).predict(test) == ours.predict(test)).all()
    assert Tree.fit(X, np.ones(400, dtype=bool)).predict(test).all()
