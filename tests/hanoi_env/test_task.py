"""The symbolic task: configurations, legality, solvers, sampler, commands."""

import random

import pytest

from hanoi_env.task import (
    AREAS,
    BLOCKS,
    Configuration,
    InvalidConfigurationError,
    distances_to_goal,
    optimal_distance,
    pick_command,
    place_command,
    sample_configuration,
    solve,
    solve_tower,
    subtasks_for_plan,
)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5])
def test_standard_tower_optimal_length(n):
    ids = list(range(1, n + 1))
    plan = solve(Configuration.tower(ids, "left"), Configuration.tower(ids, "right"))
    assert len(plan) == 2**n - 1
    assert len(subtasks_for_plan(plan)) == 2 * (2**n - 1)


@pytest.mark.parametrize("n", [3, 8, 10])
def test_recursive_tower_solver_symbolically(n):
    plan = solve_tower(n)
    assert len(plan) == 2**n - 1
    stacks = {"left": list(range(n, 0, -1)), "middle": [], "right": []}
    for m in plan:
        assert stacks[m.source][-1] == m.block
        assert not stacks[m.target] or stacks[m.target][-1] > m.block
        assert (stacks[m.target][-1] if stacks[m.target] else None) == m.onto
        stacks[m.target].append(stacks[m.source].pop())
    assert stacks["right"] == list(range(n, 0, -1))


def test_any_to_any_is_optimal_and_legal():
    rng = random.Random(0)
    ids = [1, 2, 3, 4]
    for _ in range(30):
        start = sample_configuration(ids, rng)
        goal = sample_configuration(ids, rng)
        plan = solve(start, goal)
        assert len(plan) == optimal_distance(start, goal)
        config = start
        for m in plan:
            assert m in set(config.legal_moves())
            config = config.apply(m)
        assert config == goal


def test_distance_field_covers_all_states():
    goal = Configuration.tower([1, 2, 3], "right")
    dist = distances_to_goal(goal)
    assert len(dist) == 27
    assert max(dist.values()) == 7


def test_larger_on_smaller_is_rejected_with_a_clear_message():
    with pytest.raises(InvalidConfigurationError, match="larger than block 1"):
        Configuration.from_mapping({"left": [1, 2], "middle": [], "right": []})
    with pytest.raises(ValueError, match="unknown block id 8"):
        Configuration.from_mapping({"left": [8]})
    with pytest.raises(ValueError, match="unknown area"):
        Configuration.from_mapping({"top": [1]})


def test_illegal_move_raises():
    c = Configuration.from_mapping({"left": [3, 1], "middle": [2]})
    with pytest.raises(InvalidConfigurationError):
        c.move(2, "left")  # 2 onto 1
    with pytest.raises(InvalidConfigurationError, match="not clear"):
        c.move(3, "right")


def test_sampler_is_seeded_and_valid():
    a = [sample_configuration([1, 2, 3], random.Random(5)) for _ in range(3)]
    b = [sample_configuration([1, 2, 3], random.Random(5)) for _ in range(3)]
    assert a == b
    seen = {sample_configuration([2, 3, 4], random.Random(s)) for s in range(300)}
    assert len(seen) == 27  # uniform over all valid configurations
    goal = Configuration.tower([1, 2], "right")
    assert all(sample_configuration([1, 2], s, exclude=[goal]) != goal for s in range(50))


def test_commands_match_the_paper_formats():
    assert pick_command(1) == "Pick the blue block."
    assert place_command(2, "left") == "Place the red block in the left area."
    assert place_command(3, 4) == "Place the green block on the yellow block."
    assert [BLOCKS[i].colour for i in (1, 2, 3, 4)] == ["blue", "red", "green", "yellow"]
    assert AREAS == ("left", "middle", "right")


def test_state_vector_and_key():
    c = Configuration.from_mapping({"left": [3, 1], "right": [2]})
    assert c.state_vector([1, 2, 3, 4]) == [1, 16, 0, -1]
    assert c.key() == "L3.1|M|R2"
    assert Configuration.from_mapping(c.to_mapping()) == c
