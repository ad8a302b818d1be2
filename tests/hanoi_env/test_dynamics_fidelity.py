"""The env's dynamics and proprioception match the paper's robosuite set-up (issue 10, points 1-5)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import hanoi_env
from hanoi_env.scene import SETTLE_STEPS, HanoiTableEnv
from hanoi_env.task import Configuration


def _state_env(**kwargs):
    return gym.make("HanoiRobosuite-v0", n_blocks=3, cameras=(), obs_mode="state", **kwargs).unwrapped


def _sweep(env, axis: int, degrees: float = 10.0, per_step: float = 0.5) -> list[np.ndarray]:
    """Rotate the hand about one action axis +degrees, -2 degrees, +degrees; record state[3:6]."""
    rate = np.radians(per_step) / 0.5  # OSC_POSE scales rotation actions by 0.5 rad
    n = round(degrees / per_step)
    out = []
    for sign, steps in ((1, n), (-1, 2 * n), (1, n)):
        for _ in range(steps):
            a = np.zeros(7)
            a[axis], a[6] = sign * rate, -1.0
            obs, *_ = env.step(a)
            out.append(obs["state"][3:6].astype(np.float64))
    return out


@pytest.mark.parametrize("axis,name", [(5, "yaw"), (3, "roll"), (4, "pitch")])
def test_orientation_is_continuous_around_the_working_pose(axis, name):
    """+-10 degree sweeps about the start pose in 0.5 degree steps: no step moves state[3:6] by > 0.1 rad."""
    env = _state_env()
    env.reset(seed=0)
    states = np.array(_sweep(env, axis))
    jumps = np.linalg.norm(np.diff(states, axis=0), axis=1)
    assert jumps.max() < 0.1, f"{name} sweep: orientation encoding jumps by {jumps.max():.3f} rad"
    env.close()


def test_orientation_stays_continuous_where_the_rotation_angle_crosses_pi():
    """Gripper down is a rotation of about pi: tilting across it must not flip the axis."""
    env = _state_env()
    env.reset(seed=0)
    states = np.array(_sweep(env, 3) + _sweep(env, 4))
    angles = np.linalg.norm(states, axis=1)
    assert angles.min() < np.pi < angles.max(), "the sweep did not cross a rotation of pi"
    assert np.linalg.norm(np.diff(states, axis=0), axis=1).max() < 0.1
    env.close()


def test_orientation_is_robosuites_eef_quat_through_quat2axisangle():
    from robosuite.utils.transform_utils import convert_quat, quat2axisangle

    env = _state_env()
    obs, _ = env.reset(seed=3)
    sc = env.scene
    body = sc.robots[0].robot_model.eef_name["right"]
    quat = convert_quat(np.array(sc.sim.data.get_body_xquat(body)), to="xyzw")
    np.testing.assert_allclose(obs["state"][3:6], quat2axisangle(quat), atol=1e-6)
    # gripper pointing down: a rotation of about pi (the paper: about (3.135, 0.001, 0.200))
    assert 2.9 < np.linalg.norm(obs["state"][3:6]) < 3.4
    env.close()


def _eef_trajectory(fast: bool, actions: np.ndarray) -> np.ndarray:
    scene = HanoiTableEnv(fast_controller=fast)
    scene.reset_to(Configuration.tower([1, 2, 3], "left"), np.random.default_rng(7))
    sid = scene.eef_site_id
    out = []
    for a in actions:
        scene.step(a)
        out.append(np.array(scene.sim.data.site_xpos[sid]))
    scene.close()
    return np.array(out)


def test_controller_matches_robosuites_control_loop():
    """100 random actions: our per-substep OSC equals robosuite's own loop within 1e-6 m."""
    actions = np.random.default_rng(0).uniform(-1, 1, size=(100, 7))
    ours = _eef_trajectory(True, actions)
    stock = _eef_trajectory(False, actions)
    assert np.abs(ours - stock).max() < 1e-6
    assert np.ptp(stock, axis=0).max() > 0.05  # the actions really moved the arm


def test_controller_recomputes_torques_at_every_substep():
    """Within one control step the applied arm torques change from substep to substep."""
    scene = HanoiTableEnv()
    scene.reset_to(Configuration.tower([1, 2], "left"), np.random.default_rng(0))
    seen = []
    original = scene._pre_action

    def spy(action, policy_step=False):
        original(action, policy_step)
        seen.append(np.array(scene.sim.data.ctrl[:7]))

    scene._pre_action = spy
    scene.step(np.array([1.0, 0, 0, 0, 0, 0, -1.0]))
    assert len(seen) == 25
    assert all(not np.allclose(seen[i], seen[i + 1]) for i in range(24))
    scene.close()


def test_blocks_have_robosuites_default_density():
    env = _state_env()
    env.reset(seed=0)
    sc = env.scene
    for b in sc.blocks:
        body = sc.block_body_ids[b]
        side = 2 * hanoi_env.task.BLOCKS[b].half_size
        assert sc.sim.model.body_mass[body] == pytest.approx(1000.0 * side**3, rel=1e-6)
    env.close()


def test_robot_start_pose_has_seeded_joint_noise():
    env = _state_env()
    sc = env.scene

    def joints(seed):
        env.reset(seed=seed)
        return np.array(sc.sim.data.qpos[sc.robots[0]._ref_joint_pos_indexes])

    a, b, a2 = joints(1), joints(2), joints(1)
    np.testing.assert_array_equal(a, a2)
    assert np.abs(a - b).max() > 1e-3
    home = np.array(sc.robots[0].init_qpos)
    # settling moves the arm a little; the noise itself is 0.02 rad per joint
    assert 1e-3 < np.abs(a - home).max() < 0.15
    env.close()


def test_first_observation_is_at_rest():
    """Reset settles the scene: blocks hardly move in the first steps (today: 1-4 mm of sinking)."""
    env = _state_env()
    obs, _ = env.reset(seed=0, options={"initial": {"left": [3, 2, 1]}, "goal": {"right": [3, 2, 1]}})
    z0 = obs["block_pos"][:3, 2].astype(np.float64)
    for _ in range(20):
        obs, *_ = env.step(np.zeros(7))
    assert np.abs(obs["block_pos"][:3, 2] - z0).max() < 2e-4
    assert SETTLE_STEPS == 50
    env.close()
