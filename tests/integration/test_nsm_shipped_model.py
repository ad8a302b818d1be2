"""The NSM model shipped inside nsm-agent, in the real environment, from the cameras only."""

from __future__ import annotations

import pytest

pytest.importorskip("hanoi_env")
pytest.importorskip("torch")
pytest.importorskip("diffusers")

KEYS = ("agentview_image", "wrist_image", "state")


def _play(env, agent, seed: int, options: dict, max_steps: int) -> dict:
    obs, info = env.reset(seed=seed, options=options)
    agent.reset({k: obs[k] for k in KEYS}, {**info, "episode_seed": seed})
    return _play_on(env, agent, obs, max_steps)


def _play_on(env, agent, obs, max_steps: int) -> dict:
    """Step the agent until the episode ends or ``max_steps``; returns the last step info."""
    step_info: dict = {}
    for _ in range(max_steps):
        obs, _, terminated, truncated, step_info = env.step(agent.act({k: obs[k] for k in KEYS}))
        if terminated or truncated:
            break
    return step_info


# block 2 from the middle onto block 4 on the left, seed 11
MOVE = {"initial": {"left": [4], "middle": [3, 2], "right": []}, "goal": {"left": [4, 2], "middle": [3], "right": []}}


def _start_move(env, agent) -> dict:
    """Reset env and agent to :data:`MOVE`; returns the first observation."""
    obs, info = env.reset(seed=11, options=MOVE)
    agent.reset({k: obs[k] for k in KEYS}, {**info, "episode_seed": 11})
    return obs


def test_the_shipped_model_completes_an_individual_move():
    import gymnasium as gym

    import hanoi_env  # noqa: F401
    from nsm_agent.agent import NSMAgent
    from nsm_agent.model import default_model_dir

    assert NSMAgent.availability() is None, f"the shipped model at {default_model_dir()} cannot be used"
    agent = NSMAgent()
    assert agent.privileged is False and set(agent.cameras) == {"agentview_image", "wrist_image"}
    env = gym.make("HanoiRobosuite-v0", n_blocks=3, obs_mode="rgb").unwrapped
    try:
        # a 3-block scene of the move setting: block 2 from the middle onto block 4 on the left
        options = {"initial": {"left": [4], "middle": [3, 2], "right": []},
                   "goal": {"left": [4, 2], "middle": [3], "right": []}}
        info = _play(env, agent, seed=11, options=options, max_steps=600)
    finally:
        env.close()
    assert info.get("success"), (info.get("termination"), agent.episode_record())
    assert len(agent.episode_record()["plans"][0]["plan"]) == 1  # one learned operator: the move


@pytest.mark.slow
def test_the_shipped_model_plays_a_three_block_game():
    import gymnasium as gym

    import hanoi_env  # noqa: F401
    from nsm_agent.agent import NSMAgent

    agent = NSMAgent()
    env = gym.make("HanoiRobosuite-v0", n_blocks=3, obs_mode="rgb").unwrapped
    try:
        options = {"initial": {"left": [3, 2, 1], "middle": [], "right": []},
                   "goal": {"left": [], "middle": [], "right": [3, 2, 1]}}
        info = _play(env, agent, seed=0, options=options, max_steps=7050)
    finally:
        env.close()
    assert info.get("success"), (info.get("termination"), agent.episode_record())


def test_a_replan_from_a_stale_estimate_looks_again_instead_of_giving_up():
    """A block seen where it no longer is (knocked, still moving) makes the state unplannable:
    the agent holds still, refreshes its estimates and plans again rather than ending the episode."""
    import gymnasium as gym
    import numpy as np

    import hanoi_env  # noqa: F401
    from nsm_agent.agent import Mode, NSMAgent

    agent = NSMAgent()
    env = gym.make("HanoiRobosuite-v0", n_blocks=3, obs_mode="rgb").unwrapped
    try:
        obs = _start_move(env, agent)
        # block 3 believed 10 cm to the side, between two areas, block 2 then on nothing: no plan
        # reaches the goal from there (checked: the planner proves it unsolvable)
        agent.positions[3] = agent.positions[3] + np.array([0.0, 0.1, 0.0])
        agent.tracker.estimates.clear()
        agent.replan("test: stale estimate")
        assert agent.mode is Mode.REPERCEIVE and not agent.done
        for _ in range(agent.config.recovery.reperceive_steps):
            action = agent.act({k: obs[k] for k in KEYS})
            assert np.array_equal(action[:6], np.zeros(6))  # holds still while it looks
            obs, *_ = env.step(action)
        agent.act({k: obs[k] for k in KEYS})
    finally:
        env.close()
    record = agent.episode_record()
    assert [e["event"] for e in record["events"]] == ["reperceive"]
    assert record["plans"][-1]["reason"] == "test: stale estimate" and len(record["plans"][-1]["plan"]) == 1
    assert agent.mode is Mode.ACT and abs(agent.positions[3][1] - agent.positions[2][1]) < 0.02


def test_a_grasp_that_closes_on_nothing_is_recovered_at_once():
    """Fingers closed well past the block's width hold nothing: the agent backs off and replans
    then, instead of lifting an empty hand until the sub-step times out."""
    import gymnasium as gym
    import numpy as np

    import hanoi_env  # noqa: F401
    from nsm_agent.agent import NSMAgent

    agent = NSMAgent()
    env = gym.make("HanoiRobosuite-v0", n_blocks=3, obs_mode="rgb").unwrapped
    try:
        obs = _start_move(env, agent)
        agent.executor.start("grasp")  # as if the reach had ended 10 cm above the block
        closed = None
        for t in range(60):
            action = agent.act({k: obs[k] for k in KEYS})
            if agent.episode_record()["events"]:
                closed = t
                break
            obs, *_ = env.step(action)
        aperture = float(obs["state"][6] - obs["state"][7])
    finally:
        env.close()
    events = agent.episode_record()["events"]
    assert closed is not None, "the empty grasp was not noticed within 60 steps"
    assert [e["event"] for e in events] == ["recover"] and "closed to" in events[0]["detail"], events
    assert aperture < 2 * agent.half[2] - 0.01 and np.array_equal(action[:6], np.zeros(6))


def test_a_held_block_follows_the_grip_site():
    """From the frame the fingers close on the moved block until they open, its position is
    the grip site plus the offset seen at rest (proprioception), not the camera estimate,
    which drifts for a block lifted higher than the demonstrations lifted one."""
    import gymnasium as gym
    import numpy as np

    import hanoi_env  # noqa: F401
    from nsm_agent.agent import NSMAgent

    agent = NSMAgent()
    env = gym.make("HanoiRobosuite-v0", n_blocks=3, obs_mode="rgb").unwrapped
    offsets, errors = [], []
    try:
        obs = _start_move(env, agent)
        for _ in range(400):
            action = agent.act({k: obs[k] for k in KEYS})
            if agent.executor.substep == "reach_place":
                eef = np.asarray(obs["state"][:3], dtype=np.float64)
                offsets.append(agent.positions[2] - eef)
                errors.append(np.linalg.norm(agent.positions[2] - env._world_view().block_pos[2]))
            elif offsets:
                break
            obs, *_ = env.step(action)
    finally:
        env.close()
    assert len(offsets) > 20, "the move never carried block 2"
    assert np.ptp(np.array(offsets), axis=0).max() < 1e-9  # rigidly with the grip site
    assert max(errors) < 0.015, max(errors)  # and where the block really is
    assert agent.episode_record()["events"] == []


def test_a_reach_pick_that_stands_still_at_the_block_hands_over_whatever_its_termination_says(monkeypatch):
    """With its termination at zero, a reach that has arrived at the block and stands still
    hands over to the grasp after at most STALL_STEPS steps, not after the 200-step timeout; the
    other sub-steps still need their termination to be likely (releasing mid-air drops)."""
    import gymnasium as gym
    import numpy as np

    import hanoi_env  # noqa: F401
    from nsm_agent.agent import NSMAgent, NSMAgentConfig

    stall_done = NSMAgentConfig().handover.stall_done_probability
    assert stall_done.reach_pick == 0.0
    assert min(stall_done.grasp, stall_done.reach_place, stall_done.release) > 0.1
    # a probability never exceeds the threshold 1: only the stall rule can hand over
    agent = NSMAgent(**{"handover.termination_threshold": 1.0})
    env = gym.make("HanoiRobosuite-v0", n_blocks=3, obs_mode="rgb").unwrapped
    try:
        obs = _start_move(env, agent)
        monkeypatch.setattr(agent.executor.skills, "done_probability", lambda features: 0.0)
        steps = 0
        while steps < agent.timeouts["reach_pick"]:
            action = agent.act({k: obs[k] for k in KEYS})
            if agent.executor.substep != "reach_pick":
                break
            obs, *_ = env.step(action)
            steps += 1
        reach = np.linalg.norm(env._world_view().block_pos[2] - np.asarray(obs["state"][:3]))
    finally:
        env.close()
    events = agent.episode_record()["events"]
    assert agent.executor.substep == "grasp", events
    assert [e["event"] for e in events] == ["stall"] and "reach_pick" in events[0]["detail"], events
    assert (agent.config.handover.reach_arrived_stall_steps <= steps < agent.timeouts["reach_pick"]
            and reach < 0.015), (steps, reach)


def test_a_placed_block_is_kept_where_it_was_let_go_until_the_cameras_see_it_moved():
    """After a move the agent keeps the block where it let go of it; once it is taken away
    (moved in the simulator, as a knock would), the cameras' estimates take over."""
    import gymnasium as gym
    import numpy as np

    import hanoi_env  # noqa: F401
    from nsm_agent.agent import HOLD, NSMAgent

    agent = NSMAgent()
    env = gym.make("HanoiRobosuite-v0", n_blocks=3, obs_mode="rgb").unwrapped
    try:
        obs = _start_move(env, agent)
        for _ in range(600):
            obs, *_ = env.step(agent.act({k: obs[k] for k in KEYS}))
            if agent.done:
                break
        assert agent.done and 2 in agent.tracker.anchors, agent.episode_record()
        true_before = env._world_view().block_pos[2]
        assert np.linalg.norm(agent.positions[2] - true_before) < 0.01
        # take block 2 off block 4 and put it on the right area's table, 40 cm away
        qpos = np.array([0.0, 0.22, 0.8 + agent.half[2], 1.0, 0.0, 0.0, 0.0])
        env.scene.sim.data.set_joint_qpos(env.scene.blocks[2].joints[0], qpos)
        env.scene.sim.forward()
        for _ in range(agent.config.tracking.placed_doubt_frames + agent.config.tracking.median_window + 5):
            agent.act({k: obs[k] for k in KEYS})
            obs, *_ = env.step(HOLD.copy())
        true_after = env._world_view().block_pos[2]
    finally:
        env.close()
    assert 2 not in agent.tracker.anchors
    assert np.linalg.norm(agent.positions[2] - true_after) < 0.02, (agent.positions[2], true_after)


def test_a_tower_top_seen_off_its_stack_is_pulled_onto_it(monkeypatch):
    """Perception that sees the top of the start tower 3 cm off (as it did in the acceptance
    runs' failed 4-block games) is corrected by the stack's median: the agent's estimate
    is within 1.5 cm of the block, and the first reach goes there."""
    import dataclasses

    import gymnasium as gym
    import numpy as np

    import hanoi_env  # noqa: F401
    from nsm_agent.agent import NSMAgent

    agent = NSMAgent()
    perception = agent.model.perception
    honest = perception.perceive

    def top_seen_off(*args, **kwargs):
        seen = honest(*args, **kwargs)
        if seen[1].found:
            seen[1] = dataclasses.replace(seen[1], position=seen[1].position + np.array([0.03, 0.0, 0.0]))
        return seen

    monkeypatch.setattr(perception, "perceive", top_seen_off)
    env = gym.make("HanoiRobosuite-v0", n_blocks=3, obs_mode="rgb").unwrapped
    try:
        obs, info = env.reset(seed=0)
        assert info["initial"]["left"] == [3, 2, 1], info["initial"]
        agent.reset({k: obs[k] for k in KEYS}, {**info, "episode_seed": 0})
        truth = env._world_view().block_pos[1]
    finally:
        env.close()
    assert agent.moved == 1
    assert np.linalg.norm(agent.positions[1][:2] - truth[:2]) < 0.015, (agent.positions[1], truth)


def test_the_block_under_a_lifted_one_keeps_its_estimate_from_before_the_lift(monkeypatch):
    """Once block 2 is lifted off block 3, perception that sees the uncovered block 3 3 cm
    off (as the acceptance run's failed 3-block seed 46 did) does not move the agent's
    estimate of it: block 3 stays where it was seen while covered, within 1 cm of the truth."""
    import dataclasses

    import gymnasium as gym
    import numpy as np

    import hanoi_env  # noqa: F401
    from nsm_agent.agent import NSMAgent

    agent = NSMAgent()
    perception = agent.model.perception
    honest = perception.perceive

    def uncovered_seen_off(*args, **kwargs):
        seen = honest(*args, **kwargs)
        if agent.tracker.holding and seen[3].found:  # block 2 is in the fingers
            seen[3] = dataclasses.replace(seen[3], position=seen[3].position + np.array([0.03, 0.0, 0.0]))
        return seen

    monkeypatch.setattr(perception, "perceive", uncovered_seen_off)
    env = gym.make("HanoiRobosuite-v0", n_blocks=3, obs_mode="rgb").unwrapped
    errors = []
    try:
        obs = _start_move(env, agent)
        truth = env._world_view().block_pos[3]
        for _ in range(400):
            action = agent.act({k: obs[k] for k in KEYS})
            if agent.executor.substep == "reach_place":
                errors.append(np.linalg.norm(agent.positions[3] - truth))
            elif errors:
                break
            obs, *_ = env.step(action)
    finally:
        env.close()
    assert len(errors) > 20, ("the move never carried block 2", agent.episode_record())
    assert max(errors) < 0.01, max(errors)


def test_a_block_between_two_areas_is_planned_from_the_nearest_configuration_and_moved_onto():
    """Block 4 on the table 10 cm from both the left and the middle area's centre grounds to
    no support (no plan from the perceived poses: checked here); the agent plans from the
    nearest configuration (4 on the left) and puts block 2 onto block 4 where it really is."""
    import gymnasium as gym
    import numpy as np

    import hanoi_env  # noqa: F401
    from nsm_agent.agent import HOLD, NSMAgent
    from nsm_agent.symbolic.planners import PlannerError

    agent = NSMAgent()
    env = gym.make("HanoiRobosuite-v0", n_blocks=3, obs_mode="rgb").unwrapped
    try:
        obs, info = env.reset(seed=11, options=MOVE)
        half = {int(b["id"]): float(b["half_size"]) for b in info["blocks"]}
        env.scene.sim.data.set_joint_qpos(env.scene.blocks[4].joints[0],
                                          np.array([0.0, -0.08, 0.8 + half[4], 1, 0, 0, 0]))
        env.scene.sim.forward()
        for _ in range(10):
            obs, *_ = env.step(HOLD.copy())
        agent.reset({k: obs[k] for k in KEYS}, {**info, "episode_seed": 11})
        with pytest.raises(PlannerError):
            agent.planner.plan(agent.positions)
        plan = agent.episode_record()["plans"][0]
        assert plan["grounding"] == "nearest configuration" and plan["plan"] == ["(move block2 block4 block3)"], plan
        for _ in range(600):
            obs, *_ = env.step(agent.act({k: obs[k] for k in KEYS}))
            if agent.done:
                break
        truth = env._world_view().block_pos
    finally:
        env.close()
    assert agent.done, agent.episode_record()
    # block 2 rests on block 4: its centre over block 4's top face, at the stacked height
    assert np.abs(truth[2][:2] - truth[4][:2]).max() < half[4], truth
    assert abs(truth[2][2] - truth[4][2] - half[2] - half[4]) < 0.005, truth


def _knock_and_replan(env, agent, obs, block: int, y: float, reason: str) -> dict:
    """Put ``block`` on the table at (0, ``y``), let the agent look while the arm holds still,
    then replan; returns the latest observation."""
    import numpy as np

    from nsm_agent.agent import HOLD

    env.scene.sim.data.set_joint_qpos(env.scene.blocks[block].joints[0],
                                      np.array([0.0, y, 0.8 + agent.half[block], 1, 0, 0, 0]))
    env.scene.sim.forward()
    for _ in range(agent.config.tracking.median_window + 5):
        agent.act({k: obs[k] for k in KEYS})
        obs, *_ = env.step(HOLD.copy())
    agent.replan(reason)
    return obs


def test_a_block_knocked_off_its_area_is_put_back_before_the_replan():
    """Block 2 moved 10 cm off the right area (as a timed-out grasp dropped block 4 in a traced
    5-block game): at the next replan the agent first puts it back onto the right area, then
    plans and completes the move onto block 4, which the evaluation counts as a success."""
    import gymnasium as gym

    import hanoi_env  # noqa: F401
    from nsm_agent.agent import NSMAgent

    agent = NSMAgent()
    env = gym.make("HanoiRobosuite-v0", n_blocks=3, obs_mode="rgb").unwrapped
    scene = {"initial": {"left": [4], "middle": [3], "right": [2]},
             "goal": {"left": [4, 2], "middle": [3], "right": []}}
    try:
        obs, info = env.reset(seed=11, options=scene)
        agent.reset({k: obs[k] for k in KEYS}, {**info, "episode_seed": 11})
        right = agent.model.areas["right"]["position"]
        obs = _knock_and_replan(env, agent, obs, 2, right[1] - 0.1, "test: block 2 was knocked")
        assert (agent.replacing, agent.moved, agent.onto) == (True, 2, "right"), agent.episode_record()
        step_info = _play_on(env, agent, obs, 1200)
        placed_back = [p["step"] for p in agent.episode_record()["plans"] if p["reason"].startswith("put block2")]
    finally:
        env.close()
    record = agent.episode_record()
    assert [e["event"] for e in record["events"] if e["event"] != "stall"] == ["re-place"], record
    assert len(placed_back) == 1, record
    assert step_info.get("success"), (step_info.get("termination"), record)
    assert agent.config.recovery.stray_radius_m < 0.03  # below the evaluation's on(block, area) distance (FACTS.md)


def test_a_block_that_landed_beside_the_block_it_was_put_onto_is_put_back_onto_it():
    """Block 1 on the table 6 cm beside block 2 on the right area, where it was to stand (as
    block 4 landed beside block 5 in traced 5-block games, which then found no plan): four
    stacks for three areas, block 1 goes on top of block 2 in the nearest configuration, and
    the agent first puts it back onto block 2, then completes the move."""
    import gymnasium as gym

    import hanoi_env  # noqa: F401
    from nsm_agent.agent import NSMAgent

    agent = NSMAgent()
    env = gym.make("HanoiRobosuite-v0", n_blocks=4, obs_mode="rgb").unwrapped
    scene = {"initial": {"left": [4], "middle": [3], "right": [2, 1]},
             "goal": {"left": [4, 1], "middle": [3], "right": [2]}}
    try:
        obs, info = env.reset(seed=11, options=scene)
        agent.reset({k: obs[k] for k in KEYS}, {**info, "episode_seed": 11})
        right = agent.model.areas["right"]["position"]
        obs = _knock_and_replan(env, agent, obs, 1, right[1] - 0.06, "test: block 1 landed beside block 2")
        assert (agent.replacing, agent.moved, agent.onto) == (True, 1, "block2"), agent.episode_record()
        step_info = _play_on(env, agent, obs, 1500)
    finally:
        env.close()
    record = agent.episode_record()
    # the reach for a block on the table beside a stack may time out and be retried (no
    # demonstration picks from there: the skills' weakness, not this rule's); every re-place
    # is of block 1 onto block 2, and the game ends in success
    replaces = [e["detail"] for e in record["events"] if e["event"] == "re-place"]
    assert replaces and all(d.startswith("block1 is") and "off block2" in d for d in replaces), record
    assert step_info.get("success"), (step_info.get("termination"), record)


def test_after_a_recovery_the_replan_waits_for_fresh_estimates_of_every_block():
    """A recovery with the arm already at the back-off height holds there until every block's
    median window is full again: the stray check at the replan skips a block seen only once
    (traced, 5-block seed 8: a block dragged by a timed-out grasp was re-placed one operator late)."""
    import gymnasium as gym

    import hanoi_env  # noqa: F401
    from nsm_agent.agent import Failure, FailureKind, NSMAgent

    agent = NSMAgent()
    env = gym.make("HanoiRobosuite-v0", n_blocks=3, obs_mode="rgb").unwrapped
    try:
        obs = _start_move(env, agent)
        agent.table_z = float(obs["state"][2]) - 0.2  # the arm is above the back-off height already
        estimates = agent.tracker.estimates
        estimates[2] = estimates[2][-1:]  # as if just let go of: one fresh estimate
        agent.recover(Failure(FailureKind.EXTERNAL, "a test recovery"))
        replanned_at = windows = None
        for t in range(agent.config.recovery.back_off_steps):
            action = agent.act({k: obs[k] for k in KEYS})
            if len(agent.episode_record()["plans"]) == 2:
                replanned_at, windows = t, {b: len(w) for b, w in agent.tracker.estimates.items()}
                break
            obs, *_ = env.step(action)
    finally:
        env.close()
    assert replanned_at is not None, "no replan after the back-off"
    assert replanned_at >= agent.config.tracking.median_window - 2, replanned_at
    assert all(n >= agent.config.tracking.median_window for n in windows.values()), windows


def _move_with_the_stack_perceived_off(monkeypatch, offset_m: float, max_steps: int):
    """Play :data:`MOVE` with blocks 2 and 3 (the middle stack) perceived ``offset_m`` off along the
    agentview viewing direction; returns the last step info and the agent's events."""
    import gymnasium as gym
    import numpy as np

    import hanoi_env  # noqa: F401
    from nsm_agent.agent import NSMAgent
    from nsm_agent.perception.model import PerceivedBlock

    agent = NSMAgent()
    bias = np.r_[offset_m * agent.viewing_direction, 0.0]
    perceive = agent.model.perception.perceive

    def biased(*args, **kwargs):
        out = perceive(*args, **kwargs)
        return {b: PerceivedBlock(b, p.position + bias, p.seen_by) if b in (2, 3) and p.found else p
                for b, p in out.items()}

    monkeypatch.setattr(agent.model.perception, "perceive", biased)
    env = gym.make("HanoiRobosuite-v0", n_blocks=3, obs_mode="rgb").unwrapped
    try:
        obs = _start_move(env, agent)
        info = _play_on(env, agent, obs, max_steps=max_steps)
    finally:
        env.close()
    return info, agent.episode_record()["events"]


def test_a_grasp_that_missed_a_block_perceived_off_is_retried_aimed_along_the_viewing_direction(monkeypatch):
    """A stack perceived 25 mm off towards the agentview camera (as 5-block seeds 10 and 38 saw a
    tower off the area centre): the first grasp closes beside block 2, the retry aims half a
    block farther along the viewing direction, holds it, and the move completes."""
    info, events = _move_with_the_stack_perceived_off(monkeypatch, -0.025, max_steps=1200)
    kinds = [e["event"] for e in events]
    assert info.get("success"), (info.get("termination"), events)
    assert kinds[:2] == ["recover", "grasp-search"] and "grasp of block2" in events[0]["detail"], events
    assert "+22 mm" in events[1]["detail"], events  # half of block 2's 45 mm, away from the camera


def test_a_grasp_search_that_misses_twice_aims_the_other_way(monkeypatch):
    """A stack perceived 35 mm off away from the agentview camera: the grasp at the estimate and
    the retry half a block farther away both miss (the fingers pass block 2's width on their way
    closed, which must not end the search), the next retry aims half a block the other way,
    holds it 13 mm off, and the move completes (the agent of e29f301 aimed +22 mm at every retry
    and gave up after 10 recoveries, as 4-block random seed 46 missed block 2 nine times)."""
    info, events = _move_with_the_stack_perceived_off(monkeypatch, 0.035, max_steps=1800)
    aims = [e["detail"] for e in events if e["event"] == "grasp-search"]
    assert info.get("success"), (info.get("termination"), events)
    assert len(aims) >= 2 and "+22 mm" in aims[0] and "-22 mm" in aims[1], events
