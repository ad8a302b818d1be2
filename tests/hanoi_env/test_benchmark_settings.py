"""hanoi-bench settings: fixed episode lists, recorded seeds, valid configurations."""

import pytest

from hanoi_env.benchmark.errors import UnknownSettingError, UsageError
from hanoi_env.benchmark.settings import (
    SETTINGS,
    STANDARD_SETTINGS,
    EpisodeSpec,
    episode_specs,
    get_setting,
    setting_key,
)
from hanoi_env.task import Configuration, optimal_distance, solve_tower


def test_settings_of_the_paper_and_beyond():
    unperturbed = [name for name, s in SETTINGS.items() if not s.perturbation]
    assert unperturbed == ["move", "hanoi3", "hanoi4", "hanoi5", "hanoi6", "hanoi7"]
    assert [SETTINGS[s].n_blocks for s in unperturbed] == [3, 3, 4, 5, 6, 7]
    assert STANDARD_SETTINGS == ("move", "hanoi3", "hanoi4", "hanoi5")


def test_tower_games_have_the_paper_subtask_counts():
    for name, subtasks in (("hanoi3", 14), ("hanoi4", 30), ("hanoi5", 62), ("hanoi6", 126), ("hanoi7", 254)):
        (spec,) = episode_specs(name, "tower", 1)
        assert 2 * spec.optimal_moves == subtasks
        assert spec.initial["left"] == sorted(spec.initial["left"], reverse=True)
        assert spec.goal["right"] == spec.initial["left"]


def test_move_setting_cycles_through_the_3_block_solution():
    for protocol in ("paper", "strict"):  # paper: over the 3 blocks drawn for each episode
        specs = episode_specs("move", "tower", 14, protocol=protocol)
        for spec in specs:
            assert spec.optimal_moves == 1
            move = solve_tower(list(spec.blocks))[spec.index % 7]
            start = Configuration.from_mapping(spec.initial)
            assert start.apply(move) == Configuration.from_mapping(spec.goal)
    assert episode_specs("move", "tower", 1, protocol="strict")[0].first_command() == "Pick the blue block."
    assert episode_specs("move", "tower", 1)[0].first_command() == "Pick the red block."  # blocks 2, 3, 4


def test_random_starts_are_valid_reproducible_and_not_the_goal():
    a = episode_specs("hanoi4", "random", 30, base_seed=7)
    b = episode_specs("hanoi4", "random", 30, base_seed=7)
    assert a == b
    assert [s.seed for s in a] == list(range(7, 37))
    assert len({Configuration.from_mapping(s.initial) for s in a}) > 10
    for s in a:
        assert s.initial != s.goal
        assert optimal_distance(Configuration.from_mapping(s.initial), Configuration.from_mapping(s.goal)) >= 1
    moves = episode_specs("move", "random", 10, base_seed=1)
    assert all(s.optimal_moves == 1 for s in moves)


def test_spec_roundtrip_and_reset_options():
    (spec,) = episode_specs("hanoi3", "random", 1, base_seed=5)
    assert EpisodeSpec.from_dict(spec.to_dict()) == spec
    opts = spec.reset_options()
    assert set(opts) == {"initial", "goal"}


def test_bad_setting_start_and_counts():
    with pytest.raises(UnknownSettingError, match=r"hanoi8.*move, hanoi3, hanoi4, hanoi5, hanoi6, hanoi7"):
        get_setting("hanoi8")
    with pytest.raises(UnknownSettingError, match="tower"):
        episode_specs("hanoi3", "pyramid", 2)
    with pytest.raises(UsageError):
        episode_specs("hanoi3", "tower", 0)
    with pytest.raises(UsageError):
        episode_specs("hanoi3", "tower", 2, base_seed=-1)
    assert setting_key("hanoi3", "tower") == "hanoi3"
    assert setting_key("hanoi3", "random") == "hanoi3-random"


def test_setting_groups_expand_in_order_without_repeats():
    from hanoi_env.benchmark.cli import _settings
    from hanoi_env.benchmark.settings import SETTING_GROUPS

    assert _settings("all") == list(SETTINGS) and _settings("standard") == list(STANDARD_SETTINGS)
    assert _settings("large,hanoi6,move") == ["hanoi6", "hanoi7", "move"]
    assert set(SETTING_GROUPS["robustness"]) == {n for n, s in SETTINGS.items() if s.perturbation}
    with pytest.raises(UnknownSettingError, match=r"a group: standard, large, robustness, all"):
        _settings("huge")
