"""Stack alignment and the nearest configuration of perceived block centres (nsm_agent.world)."""

from __future__ import annotations

import numpy as np

from nsm_agent.world import align_stacks, nearest_configuration

HALF = {1: 0.02, 2: 0.0225, 3: 0.025, 4: 0.0275}


def _tower(offsets: dict[int, tuple[float, float]]) -> dict[int, np.ndarray]:
    """Blocks 4..1 stacked bottom to top at (0.1, -0.2), each perturbed in xy by ``offsets``."""
    out, z = {}, 0.8
    for b in (4, 3, 2, 1):
        z += HALF[b]
        dx, dy = offsets.get(b, (0.0, 0.0))
        out[b] = np.array([0.1 + dx, -0.2 + dy, z])
        z += HALF[b]
    return out


def test_a_top_block_seen_off_its_tower_is_pulled_to_the_stack():
    seen = _tower({1: (0.034, 0.0), 2: (0.004, -0.003), 3: (-0.002, 0.001)})
    aligned = align_stacks(seen, HALF, [1, 2, 3, 4])
    for b in (1, 2, 3, 4):
        assert np.linalg.norm(aligned[b][:2] - [0.1, -0.2]) < 0.004, (b, aligned[b])
        assert aligned[b][2] == seen[b][2]  # heights stay
    assert np.linalg.norm(seen[1][:2] - [0.134, -0.2]) < 1e-12  # the input is not changed


def test_blocks_side_by_side_or_in_other_areas_do_not_link():
    side_by_side = {3: np.array([0.10, 0.0, 0.825]), 4: np.array([0.14, 0.0, 0.8275])}
    assert all(np.array_equal(v, side_by_side[b]) for b, v in align_stacks(side_by_side, HALF, [3, 4]).items())
    apart = {3: np.array([0.1, 0.0, 0.825]), 4: np.array([0.1, 0.2, 0.8775])}
    assert all(np.array_equal(v, apart[b]) for b, v in align_stacks(apart, HALF, [3, 4]).items())


def test_blocks_outside_members_neither_move_nor_vote():
    seen = _tower({1: (0.03, 0.0), 2: (0.03, 0.0)})
    aligned = align_stacks(seen, HALF, [2, 3, 4])  # block 1 was handled by the agent
    np.testing.assert_array_equal(aligned[1], seen[1])
    np.testing.assert_allclose(aligned[2][:2], [0.1, -0.2])  # median of 0.13, 0.1, 0.1


AREAS = {name: {"kind": "area", "position": [0.0, y, 0.801], "half_size": [0.045, 0.045, 0.0005]}
         for name, y in (("left", -0.18), ("middle", 0.02), ("right", 0.22))}


def test_the_nearest_configuration_of_a_tower_start_is_that_tower():
    seen = {b: p + np.array([-0.1, 0.02, 0.0]) for b, p in _tower({1: (0.012, 0.0)}).items()}  # on left
    assert nearest_configuration(seen, HALF, AREAS) == {"left": [4, 3, 2, 1], "middle": [], "right": []}


def test_a_block_between_two_areas_goes_to_the_free_one_even_when_slightly_nearer_the_taken_one():
    # block 4 on the table 9.9 cm from the middle's centre and 10.1 cm from the left's, 3 and 2 on
    # the middle: the stacks take distinct areas (a block cannot stand beside a stack on one area)
    seen = {4: np.array([0.0, -0.079, 0.8285]), 3: np.array([0.003, 0.021, 0.826]),
            2: np.array([0.0, 0.018, 0.8735])}
    assert nearest_configuration(seen, HALF, AREAS) == {"left": [4], "middle": [3, 2], "right": []}


def test_more_stacks_than_areas_put_the_highest_standing_on_top_of_the_nearest():
    seen = {4: np.array([0.0, -0.18, 0.8285]), 3: np.array([0.0, 0.02, 0.826]),
            2: np.array([0.0, 0.22, 0.8235]), 1: np.array([0.0, 0.09, 0.86])}  # 1 mid-air near middle
    assert nearest_configuration(seen, HALF, AREAS) == {"left": [4], "middle": [3, 1], "right": [2]}


def test_a_block_beside_the_stack_it_missed_goes_on_top_of_it():
    # traced (5-block seed 1): block 4 meant for block 5 on the right landed on the table 6 cm
    # beside it, four stacks for three areas; the extra one goes on top, never beneath
    seen = {3: np.array([-0.001, -0.18, 0.825]), 2: np.array([0.009, 0.02, 0.822]), 1: np.array([0.002, 0.02, 0.864]),
            4: np.array([-0.004, 0.161, 0.827]), 5: np.array([-0.009, 0.22, 0.830])}
    half = {**HALF, 5: 0.029}
    assert nearest_configuration(seen, half, AREAS) == {"left": [3], "middle": [2, 1], "right": [5, 4]}


def test_each_area_of_the_nearest_configuration_is_ordered_by_the_given_rule():
    """Without a rule each area keeps its stacks' height order; the agent passes the learned
    domain's (tests/nsm_agent/test_nsm_agent_parts.py), here a stand-in by size."""
    by_size = {**HALF, 5: 0.029}

    def largest_first(ids):
        return sorted(ids, key=lambda b: -by_size[b])

    # block 4 seen higher than blocks 3 and 2 on the middle area, whose true stack was [4, 3, 2]
    seen = {4: np.array([0.004, 0.03, 0.905]), 3: np.array([0.0, 0.02, 0.826]), 2: np.array([0.002, 0.021, 0.8735]),
            1: np.array([0.0, -0.18, 0.821])}
    assert nearest_configuration(seen, HALF, AREAS) == {"left": [1], "middle": [3, 2, 4], "right": []}
    assert nearest_configuration(seen, HALF, AREAS, order=largest_first) == \
        {"left": [1], "middle": [4, 3, 2], "right": []}
    # a larger block beside a smaller stack (more stacks than areas) is ordered into it by the rule
    beside = {2: np.array([0.0, 0.02, 0.8235]), 1: np.array([0.0, 0.02, 0.866]), 4: np.array([0.0, 0.075, 0.8285]),
              3: np.array([0.0, -0.18, 0.826]), 5: np.array([0.0, 0.22, 0.830])}
    assert nearest_configuration(beside, by_size, AREAS, order=largest_first) == \
        {"left": [3], "middle": [4, 2, 1], "right": [5]}
