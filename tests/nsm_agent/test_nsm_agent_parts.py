"""The NSM agent's parts, each alone with a fake perception or fake skills (no trained model)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from nsm_agent.agent.config import ConfigError, NSMAgentConfig, TrackingConfig
from nsm_agent.agent.executor import OperatorExecutor, demonstrated_lengths, substep_timeouts
from nsm_agent.agent.failures import AgentFailure, Failure, FailureKind, PerceptionError
from nsm_agent.agent.planning import PlanFinder
from nsm_agent.agent.provenance import RuntimeLimits, model_digest, runtime_limits
from nsm_agent.agent.recovery import Event, Mode, Recovery, next_mode
from nsm_agent.agent.tracker import BlockTracker

HALF = {1: 0.02, 2: 0.0225, 3: 0.025}
BLOCKS = {b: {"id": b, "half_size": h, "colour": c} for (b, h), c in zip(HALF.items(), ("blue", "red", "green"),
                                                                          strict=True)}
IMAGE = np.zeros((2, 2, 3), dtype=np.uint8)


@dataclass
class Seen:
    id: int
    position: np.ndarray | None
    seen_by: tuple[str, ...] = ("agentview",)

    @property
    def found(self) -> bool:
        return self.position is not None


class FakePerception:
    """Sees each block at ``positions[b]`` (None: not seen)."""

    def __init__(self, positions: dict[int, np.ndarray | None]):
        self.positions = positions

    def perceive(self, agentview, wrist, state, blocks):
        return {int(b["id"]): Seen(int(b["id"]), None if self.positions.get(int(b["id"])) is None
                                   else np.asarray(self.positions[int(b["id"])], dtype=np.float64)) for b in blocks}


def _obs(eef=(0.5, 0.5, 1.2), aperture: float = 0.08) -> dict:
    state = np.array([*eef, 0.0, 0.0, 0.0, aperture / 2, -aperture / 2])
    return {"agentview_image": IMAGE, "wrist_image": IMAGE, "state": state}


def _update(tracker, obs, moved=None, may_hold=False, releasing=False, aim=None, onto_top=None):
    return tracker.update(obs, moved=moved, may_hold=may_hold, releasing=releasing,
                          aim_shift=np.zeros(3) if aim is None else aim,
                          onto_top=onto_top or (lambda: np.array([0.0, 0.0, 0.8])))


# -- configuration ---------------------------------------------------------------------------------

def test_a_dotted_option_sets_its_field_and_the_rest_keep_their_defaults():
    config = NSMAgentConfig.from_options({"recovery.max_recoveries": 0, "grasp_search.offsets": [0, 1],
                                          "handover.stall_done_probability.grasp": 0.3})
    assert config.recovery.max_recoveries == 0 and config.grasp_search.offsets == (0, 1)
    assert config.handover.stall_done_probability.grasp == 0.3
    assert config.tracking == NSMAgentConfig().tracking
    assert NSMAgentConfig.from_dict(config.to_dict()) == config


def test_an_unknown_option_lists_the_valid_keys():
    with pytest.raises(ConfigError, match=r"unknown option 'recovery\.max_recoverie'") as err:
        NSMAgentConfig.from_options({"recovery.max_recoverie": 3})
    assert "recovery.max_recoveries" in str(err.value) and "tracking.median_window" in str(err.value)


@pytest.mark.parametrize(("key", "value", "message"), [
    ("recovery.max_recoveries", -1, r"recovery.max_recoveries must be an integer in \[0, 10000\], got -1"),
    ("tracking.occlusion_radius_m", 0.9, r"tracking.occlusion_radius_m must be a number in \[0.0, 0.5\]"),
    ("tracking.median_window", True, "tracking.median_window must be an integer"),
    ("handover.stall", "yes", "handover.stall must be true or false"),
    ("planning.planner", "ff", "planning.planner must be one of"),
    ("grasp_search.offsets", [], "grasp_search.offsets must be a non-empty list"),
    ("seed", -2, "seed must be an integer >= 0"),
])
def test_a_value_out_of_range_names_its_field_and_range(key, value, message):
    with pytest.raises(ConfigError, match=message):
        NSMAgentConfig.from_options({key: value})


def test_the_flat_option_names_of_earlier_versions_still_work():
    config = NSMAgentConfig.from_options({"max_recoveries": 2, "median_window": 3, "substep_timeout": 90,
                                          "occlusion_radius": 0.0, "planner": "pyperplan"})
    assert (config.recovery.max_recoveries, config.tracking.median_window, config.timeouts.cap) == (2, 3, 90)
    assert config.tracking.occlusion_radius_m == 0.0 and config.planning.planner == "pyperplan"


# -- tracker ---------------------------------------------------------------------------------------

def test_a_block_estimate_is_the_median_of_its_window():
    seen = {1: [0.0, 0.0, 0.82], 2: [0.2, 0.0, 0.82], 3: [0.0, 0.3, 0.82]}
    perception = FakePerception(dict(seen))
    tracker = BlockTracker(TrackingConfig(median_window=3), perception, BLOCKS)
    for x in (0.0, 0.01, 0.5):  # one outlier in three frames
        perception.positions[1] = [x, 0.0, 0.82]
        _update(tracker, _obs())
    np.testing.assert_allclose(tracker.positions[1], [0.01, 0.0, 0.82])
    assert tracker.fresh(1) and tracker.windows_full()


def test_a_block_near_the_grip_site_keeps_its_estimate():
    perception = FakePerception({1: [0.0, 0.0, 0.82], 2: [0.2, 0.0, 0.82], 3: [0.0, 0.3, 0.82]})
    tracker = BlockTracker(TrackingConfig(), perception, BLOCKS)
    _update(tracker, _obs())
    perception.positions[1] = [0.03, 0.0, 0.82]  # drifts while the hand is 4 cm above it
    _update(tracker, _obs(eef=(0.0, 0.0, 0.86)))
    np.testing.assert_allclose(tracker.positions[1], [0.0, 0.0, 0.82])
    off = BlockTracker(TrackingConfig(occlusion_radius_m=0.0, median_window=1), perception, BLOCKS)
    _update(off, _obs(eef=(0.0, 0.0, 0.86)))
    np.testing.assert_allclose(off.positions[1], [0.03, 0.0, 0.82])


def test_a_block_in_the_fingers_follows_the_grip_site_and_its_supports_are_anchored():
    # block 1 on block 3 at the origin; the fingers close on block 1 (aperture = its width)
    perception = FakePerception({1: [0.0, 0.0, 0.87], 2: [0.2, 0.0, 0.82], 3: [0.0, 0.0, 0.825]})
    tracker = BlockTracker(TrackingConfig(), perception, BLOCKS)
    _update(tracker, _obs())
    shift = np.array([0.01, 0.0, 0.0])
    contact = _update(tracker, _obs(eef=(0.0, 0.0, 0.87), aperture=0.04), moved=1, may_hold=True, aim=shift)
    assert contact is not None and contact.supports == [3] and tracker.holding
    np.testing.assert_allclose(tracker.anchors[3], [0.01, 0.0, 0.825])
    perception.positions[1] = [0.3, 0.3, 0.9]  # the camera estimate of a lifted block is no judge
    assert _update(tracker, _obs(eef=(0.0, 0.0, 1.0), aperture=0.04), moved=1, may_hold=True, aim=shift) is None
    np.testing.assert_allclose(tracker.positions[1], [0.01, 0.0, 1.0])
    tracker.undo_contact(contact)  # the grasp missed after all: the support goes back
    np.testing.assert_allclose(tracker.positions[3], [0.0, 0.0, 0.825])


def test_a_block_let_go_of_rests_on_its_support_and_stays_there_until_doubted():
    perception = FakePerception({1: [0.0, 0.0, 0.82], 2: [0.2, 0.0, 0.82], 3: [0.0, 0.3, 0.82]})
    config = TrackingConfig(median_window=1, placed_doubt_frames=3)
    tracker = BlockTracker(config, perception, BLOCKS)
    _update(tracker, _obs())
    _update(tracker, _obs(eef=(0.0, 0.0, 0.82), aperture=0.04), moved=1, may_hold=True)
    release = {"moved": 1, "releasing": True, "onto_top": lambda: np.array([0.1, 0.1, 0.79])}
    _update(tracker, _obs(eef=(0.5, 0.5, 1.0)), **release)  # the fingers opened during the release
    np.testing.assert_allclose(tracker.positions[1], [0.0, 0.0, 0.81])  # onto its support's top
    perception.positions[1] = [0.2, 0.3, 0.82]  # knocked away
    for _ in range(2):
        _update(tracker, _obs())
        assert 1 in tracker.anchors
    _update(tracker, _obs())
    assert 1 not in tracker.anchors and np.allclose(tracker.positions[1], [0.2, 0.3, 0.82])
    unanchored = BlockTracker(TrackingConfig(placed_anchors=False), perception, BLOCKS)
    _update(unanchored, _obs())
    _update(unanchored, _obs(eef=(0.0, 0.0, 0.82), aperture=0.04), moved=1, may_hold=True)
    _update(unanchored, _obs(eef=(0.5, 0.5, 1.0)), **release)
    assert not unanchored.anchors


def test_stacks_never_held_take_their_median_xy_unless_switched_off():
    perception = FakePerception({1: [0.03, 0.0, 0.91], 2: [0.0, 0.0, 0.865], 3: [0.0, 0.0, 0.825]})
    aligned = BlockTracker(TrackingConfig(), perception, BLOCKS)
    _update(aligned, _obs())
    np.testing.assert_allclose(aligned.positions[1][:2], [0.0, 0.0])
    raw = BlockTracker(TrackingConfig(align_stacks=False), perception, BLOCKS)
    _update(raw, _obs())
    np.testing.assert_allclose(raw.positions[1][:2], [0.03, 0.0])


def test_a_block_no_camera_shows_is_named():
    tracker = BlockTracker(TrackingConfig(), FakePerception({1: [0, 0, 0.82], 2: None, 3: [0, 0.3, 0.82]}), BLOCKS)
    _update(tracker, _obs())
    with pytest.raises(PerceptionError, match=r"block 2 \(red\)"):
        tracker.require_all()


# -- executor --------------------------------------------------------------------------------------

class FakeSkills:
    """A sub-policy that outputs zeros and never terminates; ``p`` is its termination's probability."""

    def __init__(self, p: float = 0.0):
        self.p, self.substep, self.steps = p, None, 0

    def start(self, substep):
        self.substep, self.steps = substep, 0

    def step(self, features):
        self.steps += 1
        return np.zeros(7, dtype=np.float32)

    def done_probability(self, features):
        return self.p

    def reseed(self, seed):
        pass


def _executor(p: float = 0.0, **handover) -> OperatorExecutor:
    config = NSMAgentConfig.from_options({f"handover.{k}": v for k, v in handover.items()})
    timeouts = substep_timeouts(demonstrated_lengths({}), config.timeouts)
    return OperatorExecutor(FakeSkills(p), config.handover, config.tracking, timeouts)


def _run_still(executor, substep, state, aim=None, steps=40) -> int | None:
    """Steps until the executor reports a stall (None: never)."""
    executor.start(substep)
    for t in range(1, steps + 1):
        if executor.stall(t, state, np.zeros(3), aim) is not None:
            return t
        executor.step(np.zeros(3))
    return None


def test_a_still_sub_step_hands_over_only_with_its_termination_likely():
    state = _obs()["state"]
    assert _run_still(_executor(p=0.2), "grasp", state) == 25
    assert _run_still(_executor(p=0.1), "grasp", state) is None  # below the grasp's 0.15
    assert _run_still(_executor(p=0.2, stall=False), "grasp", state) is None


def test_a_reach_pick_that_arrived_hands_over_sooner():
    state = _obs(eef=(0.0, 0.0, 0.9))["state"]
    assert _run_still(_executor(), "reach_pick", state, aim=np.array([0.0, 0.0, 0.91])) == 10
    assert _run_still(_executor(), "reach_pick", state, aim=np.array([0.0, 0.1, 0.91])) == 25


def test_timeouts_and_empty_grasps_are_failures_of_their_kind():
    executor = _executor()
    executor.start("grasp")
    for _ in range(200):
        executor.step(np.zeros(3))
    assert executor.timed_out() is None
    executor.step(np.zeros(3))
    assert executor.timed_out().kind is FailureKind.TIMEOUT
    empty = executor.empty_grasp(_obs(aperture=0.001)["state"], 1, HALF[1])
    assert empty.kind is FailureKind.EMPTY_GRASP and empty.kind.missed_grasp and "closed to 1 mm" in empty.reason
    assert executor.empty_grasp(_obs(aperture=0.04)["state"], 1, HALF[1]) is None


def test_timeouts_scale_the_longest_demonstration_within_floor_and_cap():
    config = NSMAgentConfig.from_options({"timeouts.factor": 3.0, "timeouts.floor": 50, "timeouts.cap": 300})
    lengths = {"reach_pick": 70, "grasp": 10, "reach_place": 150, "release": None}
    assert substep_timeouts(lengths, config.timeouts) == {"reach_pick": 210, "grasp": 50, "reach_place": 300,
                                                          "release": 300}


# -- recovery --------------------------------------------------------------------------------------

def test_the_modes_move_only_along_their_transitions():
    assert next_mode(Mode.ACT, Event.FAILED) is Mode.BACK_OFF
    assert next_mode(Mode.BACK_OFF, Event.RISEN) is Mode.ACT
    assert next_mode(Mode.ACT, Event.NO_PLAN) is Mode.REPERCEIVE
    with pytest.raises(ValueError, match="no transition from mode 'done'"):
        next_mode(Mode.DONE, Event.FAILED)


def test_a_back_off_rises_then_waits_for_fresh_estimates():
    recovery = Recovery(NSMAgentConfig().recovery)
    recovery.fail(Failure(FailureKind.TIMEOUT, "grasp did not terminate in 70 steps"))
    assert recovery.mode is Mode.BACK_OFF and recovery.recoveries == 1
    action = recovery.back_off(table_z=0.8, grip_z=0.85, windows_full=True)
    assert action is not None and action[2] == pytest.approx(0.6) and action[6] == -1  # rising, capped
    assert recovery.back_off(table_z=0.8, grip_z=0.975, windows_full=False)[2] == 0  # risen, still looking
    assert recovery.back_off(table_z=0.8, grip_z=0.975, windows_full=True) is None
    assert recovery.mode is Mode.ACT and recovery.reason.startswith("grasp did not terminate")


def test_recoveries_past_the_limit_end_the_episode():
    recovery = Recovery(NSMAgentConfig.from_options({"recovery.max_recoveries": 1}).recovery)
    recovery.fail(Failure(FailureKind.NOT_HELD, "first"))
    recovery.back_off(0.8, 0.99, True)
    with pytest.raises(AgentFailure, match="gave up after 1 recoveries; last: second"):
        recovery.fail(Failure(FailureKind.NOT_HELD, "second"))


def test_a_re_perception_holds_its_steps_then_plans_again():
    recovery = Recovery(NSMAgentConfig.from_options({"recovery.reperceive_steps": 2}).recovery)
    assert recovery.may_look_again(0) and not recovery.may_look_again(3)
    recovery.look_again("the perceived state left the plan", 1)
    assert [recovery.hold_to_look() for _ in range(3)] == [True, True, False]
    assert recovery.mode is Mode.ACT and recovery.tries == 1


# -- grasp search ----------------------------------------------------------------------------------

def test_each_missed_grasp_of_a_block_aims_the_next_offset_until_one_holds():
    from nsm_agent.agent.grasp_search import GraspSearch

    search = GraspSearch(NSMAgentConfig().grasp_search, np.array([-1.0, 0.0]))
    tracker = BlockTracker(TrackingConfig(), FakePerception({}), BLOCKS)
    aims = []
    for _ in range(3):
        aims.append(search.aim(1, 0.02))
        search.failed(1, missed_grasp=True, tracker=tracker)
    assert aims == [(0, 0.0), (1, 0.02), (2, -0.02)]
    np.testing.assert_allclose(search.aim(1, 0.02)[1] * search.viewing_direction, [-0.04, 0.0])
    search.failed(1, missed_grasp=False, tracker=tracker)  # a timeout is no miss: the next aim stays
    assert search.aim(1, 0.02)[0] == 3
    search.held(1)
    assert search.aim(1, 0.02) == (0, 0.0)
    off = GraspSearch(NSMAgentConfig.from_options({"grasp_search.enabled": False}).grasp_search, np.array([1.0, 0]))
    off.failed(1, missed_grasp=True, tracker=tracker)
    assert off.aim(1, 0.02) == (0, 0.0) and not off.shift.any()


# -- planning --------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def finder(learned):
    from nsm_hanoi_world import AREA_HALF_SIZE, AREA_XY, TABLE_OFFSET, TABLE_TOP_Z

    areas = {a: {"kind": "area", "position": [x + TABLE_OFFSET[0], y + TABLE_OFFSET[1], TABLE_TOP_Z],
                 "half_size": list(AREA_HALF_SIZE)} for a, (x, y) in AREA_XY.items()}
    goal = {"left": [], "middle": [], "right": [3, 2, 1]}
    return PlanFinder(learned, areas, HALF, goal, NSMAgentConfig().planning)


def _tower(finder, area="left") -> dict[int, np.ndarray]:
    x, y, z = finder.areas[area]["position"]
    out, top = {}, z
    for b in (3, 2, 1):
        out[b] = np.array([x, y, top + HALF[b]])
        top += 2 * HALF[b]
    return out


def test_a_plan_from_a_tower_and_its_rest_checked_against_what_is_seen(finder):
    positions = _tower(finder)
    plan = finder.plan(positions)
    assert len(plan.steps) == 7
    assert finder.reaches_goal(positions, plan.steps, also_nearest=False)
    assert not finder.reaches_goal(positions, plan.steps[1:], also_nearest=False)
    _action, moved, onto = finder.step_roles(plan.steps[0])
    assert moved == 1 and onto in finder.areas


def test_a_block_off_its_support_is_a_stray(finder):
    positions = _tower(finder)
    trusted = dict.fromkeys(positions, True)
    assert finder.stray(positions, trusted, 0.025) is None
    positions[1] = positions[1] + np.array([0.0, 0.04, 0.0])  # 4 cm beside block 2, still on it in z
    stray = finder.stray(positions, trusted, 0.025)
    assert (stray.block, stray.support, stray.area) == (1, "block2", "left") and stray.off_m == pytest.approx(0.04)
    assert finder.stray(positions, {**trusted, 1: False}, 0.025) is None  # not evidence enough


# -- provenance ------------------------------------------------------------------------------------

def test_the_model_fixes_the_back_off_height_range_and_the_demonstrations_lengths(tmp_path):
    manifest = {"runtime": {"substep_frames_max": {"reach_pick": 100}, "start_heights_m": [0.1, 0.24]}}
    limits = runtime_limits(manifest, {"reach_pick": 5})
    assert limits == RuntimeLimits({"reach_pick": 100}, (0.1, 0.24))
    assert limits.fit(NSMAgentConfig()) == NSMAgentConfig()
    high = NSMAgentConfig.from_options({"recovery.back_off_height_m": 0.3})
    with pytest.raises(ConfigError, match=r"recovery.back_off_height_m=0.3 lies outside .*\[0.100, 0.240\]"):
        limits.fit(high, explicit=True)
    assert limits.fit(high).recovery.back_off_height_m == 0.24  # a default outside moves into the range
    assert runtime_limits({}, {"reach_pick": 5}) == RuntimeLimits({"reach_pick": 5})
    (tmp_path / "a.json").write_text("1")
    first = model_digest(tmp_path)
    (tmp_path / "a.json").write_text("2")
    assert first.startswith("sha256:") and model_digest(tmp_path) != first


# -- learned legality ------------------------------------------------------------------------------

def _one_area(finder, order_bottom_up, half) -> dict[int, np.ndarray]:
    """Blocks on the middle area, perceived stacked in ``order_bottom_up`` (an illegal order, say)."""
    x, y, z = finder.areas["middle"]["position"]
    out, top = {}, z
    for b in order_bottom_up:
        out[b] = np.array([x, y, top + half[b]])
        top += 2 * half[b]
    return out


def test_the_nearest_configuration_orders_stacks_by_the_learned_rule(finder):
    seen = _one_area(finder, (1, 3, 2), HALF)  # the smallest block perceived at the bottom
    assert finder.nearest(seen) == {"left": [], "middle": [3, 2, 1], "right": []}
    assert finder.stacking.atoms, "the learned move has a static precondition between moved and onto"


REVERSED_HALF = {b: 0.03 - 0.0025 * (b - 1) for b in range(1, 6)}  # block 1 the largest


@pytest.fixture(scope="module")
def reversed_finder(tmp_path_factory):
    """A domain learned from a world whose legal stacks put larger blocks on smaller ones."""
    import nsm_hanoi_world as world

    from nsm_agent.cli import main
    from nsm_agent.symbolic.learned_domain import LearnedDomain

    mp = pytest.MonkeyPatch()
    mp.setattr(world, "block_half_size", lambda b: REVERSED_HALF[b])
    try:
        graph = world.write(world.node_transition_file(seed=0), tmp_path_factory.mktemp("rev") / "nodes.json")
    finally:
        mp.undo()
    out = tmp_path_factory.mktemp("rev-learned")
    assert main(["learn-domain", "--graph", str(graph), "--out", str(out), "--time-limit", "300"]) == 0
    learned = LearnedDomain.load(out)
    from nsm_hanoi_world import AREA_HALF_SIZE, AREA_XY, TABLE_OFFSET, TABLE_TOP_Z

    areas = {a: {"kind": "area", "position": [x + TABLE_OFFSET[0], y + TABLE_OFFSET[1], TABLE_TOP_Z],
                 "half_size": list(AREA_HALF_SIZE)} for a, (x, y) in AREA_XY.items()}
    half = {b: REVERSED_HALF[b] for b in (1, 2, 3)}
    return PlanFinder(learned, areas, half, {"left": [], "middle": [], "right": [1, 2, 3]}, NSMAgentConfig().planning)


def test_a_domain_learned_where_larger_blocks_go_on_smaller_ones_orders_stacks_so(reversed_finder):
    half = reversed_finder.half
    seen = _one_area(reversed_finder, (1, 3, 2), half)  # the largest block perceived at the bottom
    # a size rule written by hand would keep the largest at the bottom: [1, 2, 3]
    assert reversed_finder.nearest(seen) == {"left": [], "middle": [3, 2, 1], "right": []}
    assert half[3] < half[2] < half[1]  # smallest at the bottom: what that world's rule allows


# -- the agent wired from fakes --------------------------------------------------------------------

class _Policy:
    """A diffusion policy stand-in: chunks of zero actions, gripper open."""

    class cfg:  # the attribute name DiffusionPolicy has
        n_obs_steps = 1
        n_action_steps = 4

    def sample(self, obs, generator=None):
        import torch

        chunk = torch.zeros((1, 4, 7))
        chunk[..., 6] = -1.0
        return chunk


class _Termination:
    def __init__(self, p: float):
        self.p = p

    def predict_proba(self, x):
        return np.array([[1.0 - self.p, self.p]])


class _Library:
    """A skill library whose sub-policies never terminate (their termination says ``p``)."""

    def __init__(self, p: float = 0.0):
        from nsm_agent.skills.demonstrations import SUBSTEPS

        self.policies = {s: _Policy() for s in SUBSTEPS}
        self.summary: dict = {}
        self._termination = _Termination(p)

    def compiled_termination(self, substep):
        return self._termination


@pytest.fixture
def fake_model(finder, tmp_path):
    """An NSM model of fakes around the learned test domain: perception sees a 3-block tower."""
    from nsm_agent.model import NSMModel

    perception = FakePerception(_tower(finder))
    perception.prior = type("Prior", (), {"projection": np.array([[0.0, 1, 0, 0], [0, 0, -1, 0], [-1, 0, 0, 0]])})()
    return NSMModel(tmp_path, {}, finder.domain, perception, _Library(), finder.areas)


def _info():
    return {"blocks": list(BLOCKS.values()), "goal": {"left": [], "middle": [], "right": [3, 2, 1]},
            "episode_seed": 0}


def test_the_agent_plans_from_what_it_sees_without_the_start_configuration(fake_model):
    pytest.importorskip("torch")
    from nsm_agent.agent import NSMAgent

    agent = NSMAgent(model=fake_model)
    agent.reset(_obs(), _info())  # the info has no "initial": the agent never needs it
    plan = agent.episode_record()["plans"][0]
    assert plan["reason"] == "start" and len(plan["plan"]) == 7 and agent.moved == 1
    assert agent.agent_config["preset"] == "full" and agent.model_digest.startswith("sha256:")


def test_a_timeout_backs_off_in_full_and_hands_over_in_paper(fake_model):
    pytest.importorskip("torch")
    from nsm_agent.agent import Mode, NSMAgent

    full = NSMAgent(model=fake_model, **{"timeouts.cap": 5, "handover.stall": False})
    full.reset(_obs(), _info())
    for _ in range(6):
        full.act(_obs())
    assert full.mode is Mode.BACK_OFF and [e["event"] for e in full.episode_record()["events"]] == ["recover"]
    paper = NSMAgent(model=fake_model, preset="paper", **{"timeouts.cap": 5})
    paper.reset(_obs(), _info())
    for _ in range(6):
        paper.act(_obs())
    assert paper.mode is Mode.ACT and paper.executor.substep == "grasp" and paper.recoveries == 0
    assert [e["event"] for e in paper.episode_record()["events"]] == ["timeout"]
    assert paper.agent_config["preset"] == "paper" and paper.agent_config["recovery"]["back_off"] is False


def test_a_scene_without_a_plan_is_planned_from_its_nearest_configuration_unless_switched_off(fake_model, finder):
    pytest.importorskip("torch")
    from nsm_agent.agent import AgentFailure, NSMAgent

    left, middle = (np.asarray(finder.areas[a]["position"]) for a in ("left", "middle"))
    seen = _tower(finder)
    seen[1] = np.r_[(left[:2] + middle[:2]) / 2, left[2] + HALF[1]]  # on the table between two areas
    fake_model.perception.positions = seen
    agent = NSMAgent(model=fake_model)
    agent.reset(_obs(), _info())
    plan = agent.episode_record()["plans"][0]
    assert plan["grounding"] == "nearest configuration", plan
    assert [e["event"] for e in agent.episode_record()["events"]] == ["nearest-configuration"]
    strict = NSMAgent(model=fake_model, **{"planning.nearest_configuration": False})
    with pytest.raises(AgentFailure, match="planning from the perceived state failed"):
        strict.reset(_obs(), _info())
