"""robosuite's OSC_POSE torque update, at every physics substep, without its per-call overhead.

robosuite recomputes the arm's operational-space torques at each of the 25 physics substeps
of a 20 Hz control step. Most of a state-only control step goes to the Python around that
maths (controller bookkeeping, name lookups, fresh Jacobian buffers, action-limit
properties rebuilt on every call), not to the maths itself. :class:`FastOSCUpdate` repeats
exactly the per-substep part of :meth:`robosuite.controllers.parts.arm.osc.OperationalSpaceController.run_controller`:
Jacobians and mass matrix through direct MuJoCo calls into preallocated buffers, then the
controller's arithmetic, in robosuite's order, as one numba-compiled function that calls
robosuite's own compiled helpers (:func:`~robosuite.utils.control_utils.opspace_matrices`,
:func:`~robosuite.utils.control_utils.nullspace_torques`,
:func:`~robosuite.utils.control_utils.orientation_error`), so the torques are the same numbers.

Why not robosuite's code itself: it runs at about 110 control steps/s here, below stock
``Stack``; this update gives the same trajectories (``tests/hanoi_env/test_dynamics_fidelity.py``
checks them against robosuite's loop to 1e-6 m) at a fraction of the cost.

Scope, checked at construction (:class:`UnsupportedControllerError` otherwise): a
fixed-base arm with robosuite's OSC_POSE in ``fixed`` impedance mode, delta input in the
``base`` frame, no interpolators, uncoupled position/orientation, and a gripper whose
command does not change between policy steps (robosuite's ``SimpleGripController`` without
an interpolator). Policy steps still go through robosuite (goal setting, gripper command,
the robot's proprioception buffers); only the 24 substeps in between use this update.
"""

from __future__ import annotations

import mujoco
import numpy as np
from robosuite.utils.control_utils import nullspace_torques, opspace_matrices, orientation_error
from robosuite.utils.numba import jit_decorator

__all__ = ["FastOSCUpdate", "UnsupportedControllerError"]


class UnsupportedControllerError(RuntimeError):
    """The robot's controller configuration is outside what :class:`FastOSCUpdate` reproduces."""


class FastOSCUpdate:
    """Per-substep OSC torques for one robosuite arm, equal to robosuite's ``run_controller``."""

    def __init__(self, robot, arm: str = "right"):
        controller = robot.part_controllers[arm]
        checks = {
            "controller is OSC (has goal_ori)": hasattr(controller, "goal_ori"),
            "impedance_mode == 'fixed'": getattr(controller, "impedance_mode", None) == "fixed",
            "input_ref_frame == 'base'": getattr(controller, "input_ref_frame", None) == "base",
            "no position interpolator": getattr(controller, "interpolator_pos", None) is None,
            "no orientation interpolator": getattr(controller, "interpolator_ori", None) is None,
            "uncoupled position/orientation": bool(getattr(controller, "uncoupling", False)),
            "lite physics (mj_step1/mj_step2 loop)": bool(getattr(controller, "lite_physics", False)),
        }
        for part, ctrl in robot.part_controllers.items():
            if part != arm:
                checks[f"{part} controller has no interpolator"] = getattr(ctrl, "interpolator", None) is None
        failed = [name for name, ok in checks.items() if not ok]
        if failed:
            raise UnsupportedControllerError(f"FastOSCUpdate cannot reproduce this controller: {', '.join(failed)}")
        self.controller = controller
        sim = controller.sim
        self.model = sim.model._model
        self.data = sim.data._data
        m = self.model
        self.eef_site = m.site(controller.ref_name).id
        self.base_site = m.site(f"{controller.naming_prefix}{controller.part_name}_center").id
        self.qpos_index = np.asarray(controller.qpos_index, dtype=np.int64)
        self.qvel_index = np.asarray(controller.qvel_index, dtype=np.int64)
        actuators = robot._ref_actuators_indexes_dict[arm]
        self.actuators = np.asarray(actuators)
        self.ctrl_low = np.array(m.actuator_ctrlrange[self.actuators, 0])
        self.ctrl_high = np.array(m.actuator_ctrlrange[self.actuators, 1])
        nv = m.nv
        self._jacp = np.zeros((3, nv))
        self._jacr = np.zeros((3, nv))
        self._base_jacp = np.zeros((3, nv))
        self._base_jacr = np.zeros((3, nv))
        self._full_mass = np.zeros((nv, nv))
        # A base welded to the world has zero velocity and, between resets, a constant pose:
        # robosuite's base-velocity terms are then exact zeros and need no Jacobian.
        self.base_is_fixed = int(m.body_weldid[m.site_bodyid[self.base_site]]) == 0
        self._zeros3 = np.zeros(3)

    def apply(self) -> np.ndarray:
        """Compute the arm torques for the current state (after ``mj_step1``) and write ``ctrl``."""
        c = self.controller
        m, d = self.model, self.data
        mujoco.mj_jacSite(m, d, self._jacp, self._jacr, self.eef_site)
        mujoco.mj_fullM(m, self._full_mass, d.qM)
        if self.base_is_fixed:
            base_pos_vel = base_ori_vel = self._zeros3
        else:
            mujoco.mj_jacSite(m, d, self._base_jacp, self._base_jacr, self.base_site)
            base_pos_vel = np.dot(self._base_jacp, d.qvel)
            base_ori_vel = np.dot(self._base_jacr, d.qvel)
        torques = _osc_torques(
            self._jacp, self._jacr, d.qvel, d.qpos, self.qvel_index, self.qpos_index, self._full_mass,
            d.qfrc_bias, d.site_xpos[self.eef_site], d.site_xmat[self.eef_site].reshape(3, 3),
            d.site_xpos[self.base_site], d.site_xmat[self.base_site].reshape(3, 3), base_pos_vel, base_ori_vel,
            np.asarray(c.goal_pos, dtype=np.float64), np.asarray(c.goal_ori, dtype=np.float64),
            np.asarray(c.kp, dtype=np.float64), np.asarray(c.kd, dtype=np.float64),
            np.asarray(c.initial_joint, dtype=np.float64),
        )
        c.torques = torques
        d.ctrl[self.actuators] = np.clip(torques, self.ctrl_low, self.ctrl_high)
        return torques


@jit_decorator  # robosuite's own numba switch (robosuite.macros.ENABLE_NUMBA), like its helpers
def _osc_torques(jacp, jacr, qvel, qpos, qvel_index, qpos_index, full_mass, qfrc_bias, ref_pos, ref_ori_mat,
                 origin_pos, origin_ori, base_pos_vel, base_ori_vel, goal_pos, goal_ori, kp, kd, initial_joint):
    """robosuite's ``OperationalSpaceController.run_controller`` (fixed impedance, base frame,
    no interpolator, uncoupled), step by step in the same order, as one compiled call."""
    n = qvel_index.shape[0]
    J_pos = np.empty((3, n))
    J_ori = np.empty((3, n))
    mass_matrix = np.empty((n, n))
    joint_pos = np.empty(n)
    joint_vel = np.empty(n)
    bias = np.empty(n)
    for j in range(n):
        J_pos[:, j] = jacp[:, qvel_index[j]]
        J_ori[:, j] = jacr[:, qvel_index[j]]
        joint_pos[j] = qpos[qpos_index[j]]
        joint_vel[j] = qvel[qvel_index[j]]
        bias[j] = qfrc_bias[qvel_index[j]]
        for k in range(n):
            mass_matrix[j, k] = full_mass[qvel_index[j], qvel_index[k]]
    J_full = np.vstack((J_pos, J_ori))
    ref_pos_vel = np.dot(jacp, qvel)
    ref_ori_vel = np.dot(jacr, qvel)

    desired_world_pos = origin_pos + np.dot(origin_ori, goal_pos)
    desired_world_ori = np.dot(origin_ori, goal_ori)
    ori_error = orientation_error(desired_world_ori, ref_ori_mat)
    position_error = desired_world_pos - ref_pos
    vel_pos_error = -(ref_pos_vel - base_pos_vel)
    desired_force = np.multiply(position_error, kp[0:3]) + np.multiply(vel_pos_error, kd[0:3])
    vel_ori_error = -(ref_ori_vel - base_ori_vel)
    desired_torque = np.multiply(ori_error, kp[3:6]) + np.multiply(vel_ori_error, kd[3:6])
    _lambda_full, lambda_pos, lambda_ori, nullspace_matrix = opspace_matrices(mass_matrix, J_full, J_pos, J_ori)
    decoupled_wrench = np.concatenate((np.dot(lambda_pos, desired_force), np.dot(lambda_ori, desired_torque)))
    torques = np.dot(J_full.T, decoupled_wrench) + bias
    torques += nullspace_torques(mass_matrix, nullspace_matrix, initial_joint, joint_pos, joint_vel)
    return torques
