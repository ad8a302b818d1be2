"""Shared fixtures: generated Hanoi node-transition files and one learned domain."""

from __future__ import annotations

from pathlib import Path

import nsm_hanoi_world as world
import pytest

from nsm_agent.cli import main
from nsm_agent.symbolic.graph import TransitionGraph
from nsm_agent.symbolic.learned_domain import LearnedDomain


@pytest.fixture(scope="session")
def nsm_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An nsm-50-like file: 50 demonstrations, feasible 3-block graphs, 2-block sub-scenes."""
    return world.write(world.node_transition_file(seed=0), tmp_path_factory.mktemp("nsm") / "node_transitions.json")


@pytest.fixture(scope="session")
def learned_dir(nsm_file: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The output directory of ``nsm-agent learn-domain`` on :func:`nsm_file`."""
    out = tmp_path_factory.mktemp("learned")
    assert main(["learn-domain", "--graph", str(nsm_file), "--out", str(out), "--time-limit", "300"]) == 0
    return out


@pytest.fixture(scope="session")
def learned(learned_dir: Path) -> LearnedDomain:
    return LearnedDomain.load(learned_dir)


hanoi_graph = world.hanoi_graph


@pytest.fixture(scope="session")
def graph3() -> TransitionGraph:
    return hanoi_graph(3)


@pytest.fixture(scope="session")
def graph4() -> TransitionGraph:
    return hanoi_graph(4)


@pytest.fixture(scope="session")
def graph5() -> TransitionGraph:
    return hanoi_graph(5)
