"""Collection presets: deterministic lists, and what nsm-100 adds to nsm-50."""

from collections import Counter

import pytest

from hanoi_env.collect.presets import NSM_100_BASE, PRESETS, episode_specs
from hanoi_env.task import Configuration


def _moved(spec):
    """(moved block, block it lands on or None) of a single-move spec."""
    before, after = Configuration.coerce(spec.initial), Configuration.coerce(spec.goal)
    (move,) = [m for m in before.legal_moves() if before.apply(m) == after]
    return move.block, move.onto


def test_nsm_100_begins_with_nsm_50_and_is_deterministic():
    base, extended = episode_specs("nsm-50", seed=4), episode_specs("nsm-100", seed=4)
    assert len(extended) == PRESETS["nsm-100"]["episodes"] == 100
    assert extended[:NSM_100_BASE] == base
    assert episode_specs("nsm-100", seed=4) == extended
    assert episode_specs("nsm-100", seed=5)[NSM_100_BASE:] != extended[NSM_100_BASE:]


def test_nsm_100_moves_the_larger_blocks_in_three_block_scenes():
    extra = episode_specs("nsm-100", seed=0)[NSM_100_BASE:]
    assert all(len(s.block_ids) == 3 and max(s.block_ids) >= 4 for s in extra)
    assert any(5 in s.block_ids for s in extra)  # the purple block, never in nsm-50
    moves = Counter(_moved(s) for s in extra)
    assert all(block >= 4 or (onto or 0) >= 4 for block, onto in moves)
    assert moves[(4, 5)] >= 5  # block 4 onto block 5: every 5-block game does it
    assert all(s.kind == "stack" for s in extra)


@pytest.mark.parametrize("n_blocks", [1, 2, 4, 5])
def test_nsm_100_other_block_counts_still_yield_legal_single_moves(n_blocks):
    for spec in episode_specs("nsm-100", seed=1, n_blocks=n_blocks)[NSM_100_BASE:]:
        assert len(spec.block_ids) == n_blocks
        _moved(spec)  # exactly one legal move apart
