"""The robosuite scene: a Panda at a table with numbered blocks and three visual areas.

:class:`HanoiTableEnv` is a robosuite :class:`ManipulationEnv` laid out with robosuite's
hooks (``_load_model``, ``_setup_references``, ``_reset_internal``, ...). It knows
geometry, not rules: the Gymnasium layer (:mod:`hanoi_env.env`) owns the task and the
evaluation detector.

Geometry (``FACTS.md``): table full size (0.8, 0.8, 0.05), top at z = 0.8; area centres in
the table frame left (0, -0.18), middle (0, 0.02), right (0, 0.22); block half-sizes from
:data:`hanoi_env.task.BLOCKS`. The model holds blocks 1..5 (1..n for a 6- or 7-block game:
:func:`hanoi_env.task.model_block_count`); blocks not in play in an episode are parked off the
table, out of both cameras' view, so a different block subset needs no model rebuild.

Control: robosuite's OSC_POSE loop, torques recomputed at every one of the 25 physics
substeps of a control step (:mod:`hanoi_env.osc` computes the substeps between policy
steps with robosuite's maths and less overhead). robosuite's default initial joint noise
(Gaussian, 0.02 rad) is drawn from the reset's generator; every reset ends with
:data:`SETTLE_STEPS` settling steps.

Speed: robosuite recomputes every observable at each of the 25 physics substeps of a
control step; nothing here reads robosuite observables (the Gymnasium layer reads the
simulator state directly and renders through :mod:`hanoi_env.rendering`), so
``_update_observables`` and ``_get_observations`` are reduced to no-ops.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Mapping

import numpy as np
from robosuite.controllers import load_composite_controller_config
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
from robosuite.models.arenas import TableArena
from robosuite.models.objects import BoxObject
from robosuite.models.tasks import ManipulationTask
from robosuite.utils.placement_samplers import ObjectPositionSampler

from hanoi_env.appearance import AREA_FRAME_RGBA, AREA_FRAME_SIZE, build_area_frame, build_block
from hanoi_env.meshes import simplify_visual_meshes
from hanoi_env.osc import FastOSCUpdate
from hanoi_env.spec import CONTROL_FREQ
from hanoi_env.task import AREAS, BASE_MODEL_BLOCKS, BLOCKS, Configuration

TABLE_FULL_SIZE = (0.8, 0.8, 0.05)
TABLE_TOP_Z = 0.8
TABLE_OFFSET = (0.0, 0.0, TABLE_TOP_Z)
AREA_CENTRES_TABLE: dict[str, tuple[float, float]] = {
    "left": (0.0, -0.18),
    "middle": (0.0, 0.02),
    "right": (0.0, 0.22),
}
# The detector's reference square of an area (area_centre's height, node_transitions.json's
# half_size): a 1 mm plate, never drawn. What the cameras see is the paper's frame,
# AREA_FRAME_SIZE (outer x, y, rim height; visual only, see hanoi_env.appearance).
AREA_HALF_SIZE = (0.045, 0.045, 0.0005)
AREA_RGBA = AREA_FRAME_RGBA
NOISE_MAX_RADIUS = 0.025  # stack position noise is truncated here (see StackPlacementSampler)
PARKING_Y0 = 3.0  # parked blocks sit on the floor far to the side, out of view
# Control steps of SETTLE_ACTION run inside every reset, not counted as episode steps (the
# paper's runner: 50 neutral steps). Zero arm deltas, gripper open (LIBERO's dummy action).
SETTLE_STEPS = 50
SETTLE_ACTION = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0])


def area_centre(area: str) -> np.ndarray:
    """World-frame centre of an area's top surface."""
    x, y = AREA_CENTRES_TABLE[area]
    return np.array([TABLE_OFFSET[0] + x, TABLE_OFFSET[1] + y, TABLE_TOP_Z + 2 * AREA_HALF_SIZE[2]])


def nominal_block_positions(config: Configuration) -> dict[int, np.ndarray]:
    """Noise-free world positions of the block centres for a configuration."""
    out: dict[int, np.ndarray] = {}
    for area in AREAS:
        base = area_centre(area)
        z = TABLE_TOP_Z
        for b in config.stack(area):
            h = BLOCKS[b].half_size
            out[b] = np.array([base[0], base[1], z + h])
            z += 2 * h
    return out


class StackPlacementSampler(ObjectPositionSampler):
    """Places blocks as stacks on the areas with shared Gaussian x,y noise per stack.

    A robosuite placement sampler with an explicit ``rng``: call :meth:`set_configuration`
    before :meth:`sample`. Blocks of the model that are not in the configuration are
    parked off the table.
    """

    def __init__(self, blocks: Mapping[int, BoxObject], position_noise_std: float, rng: np.random.Generator):
        super().__init__(
            name="StackSampler",
            mujoco_objects=list(blocks.values()),
            ensure_object_boundary_in_range=False,
            ensure_valid_placement=False,
            rng=rng,
        )
        self.blocks = dict(blocks)
        self.position_noise_std = float(position_noise_std)
        self.configuration: Configuration | None = None
        self.drop_gap = 0.0005  # small gap between stacked blocks so nothing starts interpenetrating

    def set_configuration(self, config: Configuration) -> None:
        self.configuration = config

    def _stack_noise(self) -> np.ndarray:
        """Gaussian x,y offset of one stack, redrawn beyond ``NOISE_MAX_RADIUS``.

        The truncation keeps every initial block within the evaluation detector's
        ``on(block, area)`` radius (0.03 m), so a start state always reads as the
        configuration it was built from (untruncated, about 1 stack in 90 would not).
        """
        if self.position_noise_std <= 0:
            return np.zeros(2)
        while True:
            noise = self.rng.normal(0.0, self.position_noise_std, size=2)
            if np.hypot(*noise) <= NOISE_MAX_RADIUS:
                return noise

    def sample(self, fixtures=None, reference=None, on_top=True):
        if self.configuration is None:
            raise RuntimeError("StackPlacementSampler.sample() before set_configuration()")
        quat = np.array([1.0, 0.0, 0.0, 0.0])
        placements = {}
        for area in AREAS:
            centre = area_centre(area)
            noise = self._stack_noise()
            z = TABLE_TOP_Z + self.drop_gap
            for b in self.configuration.stack(area):
                h = BLOCKS[b].half_size
                pos = np.array([centre[0] + noise[0], centre[1] + noise[1], z + h])
                z += 2 * h + self.drop_gap
                obj = self.blocks[b]
                placements[obj.name] = (tuple(pos), tuple(quat), obj)
        present = set(self.configuration.blocks)
        for b, obj in self.blocks.items():
            if b not in present:
                pos = (0.0, PARKING_Y0 + 0.2 * b, BLOCKS[b].half_size)
                placements[obj.name] = (pos, tuple(quat), obj)
        return placements


# robosuite controller attributes the next steps depend on that a step does not recompute
# from the simulation: the OSC goal pose and the posture (joints, pose) kept from the reset
CONTROLLER_STATE = ("initial_joint", "initial_ref_pos", "initial_ref_ori_mat", "goal_pos", "goal_ori")


class HanoiTableEnv(ManipulationEnv):
    """Panda + table + blocks 1..``n_model_blocks`` + three visual areas, OSC_POSE at 20 Hz.

    Not meant to be used directly: :class:`hanoi_env.env.HanoiRobosuiteEnv` wraps it.
    """

    def __init__(
        self,
        position_noise_std: float = 0.01,
        visual_mesh_faces: int | None = 1500,
        fast_controller: bool = True,
        settle_steps: int = SETTLE_STEPS,
        seed: int | None = None,
        n_model_blocks: int = BASE_MODEL_BLOCKS,
        n_distractors: int = 0,
        **kwargs,
    ):
        if not BASE_MODEL_BLOCKS <= n_model_blocks <= len(BLOCKS):
            raise ValueError(f"n_model_blocks={n_model_blocks!r} must be from {BASE_MODEL_BLOCKS} to {len(BLOCKS)}")
        self.n_model_blocks = int(n_model_blocks)
        self.n_distractors = int(n_distractors)  # the perturbation's extra bodies (hanoi_env.perturbations)
        self.distractors: list = []
        self._placements: dict[str, np.ndarray] = {}  # the next reset's extra object poses (reset_to)
        self.position_noise_std = position_noise_std
        self.visual_mesh_faces = visual_mesh_faces
        self.fast_controller = bool(fast_controller)
        self.settle_steps = int(settle_steps)
        self._before_last_settle: dict[str, np.ndarray] | None = None  # init_state()
        self._fast_osc: FastOSCUpdate | None = None
        self.table_full_size = TABLE_FULL_SIZE
        self.table_offset = np.array(TABLE_OFFSET)
        self.blocks: dict[int, BoxObject] = {}
        self.areas: dict[str, BoxObject] = {}
        self.placement_initializer: StackPlacementSampler | None = None
        self._initial_configuration = Configuration.tower([1, 2, 3], "left")
        controller = load_composite_controller_config(controller="BASIC", robot="Panda")
        # A single fixed-base arm: drop the parts a Panda lacks (robosuite warns about each).
        controller["body_parts"] = {k: v for k, v in controller["body_parts"].items() if k == "right"}
        super().__init__(
            robots="Panda",
            controller_configs=controller,
            gripper_types="default",
            initialization_noise="default",  # robosuite's: Gaussian, 0.02 rad per joint, from self.rng
            use_camera_obs=False,
            has_renderer=False,
            has_offscreen_renderer=False,
            control_freq=CONTROL_FREQ,
            horizon=10**9,
            ignore_done=True,
            hard_reset=False,
            seed=seed,
            **kwargs,
        )

    # -- robosuite hooks --------------------------------------------------------------------
    def _load_model(self) -> None:
        super()._load_model()
        xpos = self.robots[0].robot_model.base_xpos_offset["table"](self.table_full_size[0])
        self.robots[0].robot_model.set_base_xpos(xpos)
        arena = TableArena(table_full_size=self.table_full_size, table_offset=self.table_offset)
        arena.set_origin([0, 0, 0])
        for area in AREAS:
            frame = build_area_frame(f"area_{area}", outer=AREA_FRAME_SIZE, rgba=AREA_RGBA)
            body = frame.get_obj()
            centre = area_centre(area)
            body.set("pos", f"{centre[0]} {centre[1]} {TABLE_TOP_Z}")  # the frame stands on the table
            arena.worldbody.append(body)
            arena.merge_assets(frame)
            self.areas[area] = frame
        for b in range(1, self.n_model_blocks + 1):
            # robosuite's default density (1000 kg/m^3), as in the paper's environment
            self.blocks[b] = build_block(b, friction=[1.0, 0.005, 0.0001])
        self.placement_initializer = StackPlacementSampler(self.blocks, self.position_noise_std, self.rng)
        self.distractors = [self._distractor(i) for i in range(self.n_distractors)]
        self.model = ManipulationTask(
            mujoco_arena=arena,
            mujoco_robots=[robot.robot_model for robot in self.robots],
            mujoco_objects=list(self.blocks.values()) + self.distractors,
        )
        if self.visual_mesh_faces is not None:
            simplify_visual_meshes(self.model.asset, self.model.worldbody, self.visual_mesh_faces)

    @staticmethod
    def _distractor(i: int):
        """Distractor body ``i`` (shape and size of its slot in :data:`hanoi_env.perturbations.DISTRACTOR_SLOTS`)."""
        from robosuite.models.objects import CylinderObject

        from hanoi_env.perturbations import DISTRACTOR_SLOTS

        shape, half = DISTRACTOR_SLOTS[i]
        if shape == "box":
            return BoxObject(name=f"distractor{i}", size=[half] * 3, rgba=[0.5, 0.5, 0.5, 1.0],
                             friction=[1.0, 0.005, 0.0001])
        return CylinderObject(name=f"distractor{i}", size=[half, half], rgba=[0.5, 0.5, 0.5, 1.0],
                              friction=[1.0, 0.005, 0.0001])

    def _setup_references(self) -> None:
        super()._setup_references()
        self.block_body_ids = {b: self.sim.model.body_name2id(o.root_body) for b, o in self.blocks.items()}
        self.block_geom_ids = {
            b: [self.sim.model.geom_name2id(g) for g in o.contact_geoms] for b, o in self.blocks.items()
        }
        gripper = self.robots[0].gripper["right"]
        self.finger_pad_geom_ids = {
            side: [self.sim.model.geom_name2id(g) for g in gripper.important_geoms[f"{side}_fingerpad"]]
            for side in ("left", "right")
        }
        self.eef_site_id = self.robots[0].eef_site_id["right"]
        self.gripper_qpos_idx = list(self.robots[0]._ref_gripper_joint_pos_indexes["right"])
        self.eef_body_id = self.sim.model.body_name2id(self.robots[0].robot_model.eef_name["right"])

    def _reset_internal(self) -> None:
        super()._reset_internal()
        # robosuite (re)creates the robot's controllers in its reset: bind to the current one.
        self._fast_osc = FastOSCUpdate(self.robots[0], "right") if self.fast_controller else None
        assert self.placement_initializer is not None
        self.placement_initializer.rng = self.rng
        self.placement_initializer.set_configuration(self._initial_configuration)
        for pos, quat, obj in self.placement_initializer.sample().values():
            self.sim.data.set_joint_qpos(obj.joints[0], np.concatenate([np.array(pos), np.array(quat)]))
        for i, obj in enumerate(self.distractors):  # parked beside the blocks' parking unless placed
            half = obj.size[0] if obj.size is not None else 0.02
            parked = np.array([0.0, -PARKING_Y0 - 0.2 * i, half + 0.0005, 1.0, 0.0, 0.0, 0.0])
            self.sim.data.set_joint_qpos(obj.joints[0], self._placements.get(obj.name, parked))

    def _pre_action(self, action, policy_step=False):
        # robosuite's control loop: torques recomputed at every 2 ms physics substep. Policy
        # steps go through robosuite itself (goal, gripper command, proprioception buffers);
        # the substeps in between through the same OSC maths without robosuite's per-call
        # overhead (hanoi_env.osc; equal trajectories, tested).
        if policy_step or self._fast_osc is None:
            super()._pre_action(action, policy_step)
        else:
            self._fast_osc.apply()

    def _setup_observables(self):
        # Nothing reads robosuite observables (see module docstring).
        return OrderedDict()

    def _update_observables(self, force: bool = False) -> None:
        return None

    def _get_observations(self, force_update: bool = False):
        return OrderedDict()

    def reward(self, action=None) -> float:
        return 0.0

    def _check_success(self) -> bool:
        return False

    # -- used by the Gymnasium layer --------------------------------------------------------
    def reset_to(self, config: Configuration, rng: np.random.Generator,
                 init_state: Mapping[str, np.ndarray] | None = None,
                 placements: Mapping[str, np.ndarray] | None = None) -> None:
        """Reset the simulation with blocks stacked as ``config``, noise drawn from ``rng``.

        ``init_state``: a :meth:`init_state` of a reset of the same ``config``; the last
        settling step then starts from it, so this reset ends where that one ended, bit for
        bit (observations included), whatever ``rng`` drew. ``placements``: object name -> free-joint
        pose (x, y, z, qw, qx, qy, qz) of the distractors in play; the others are parked."""
        self.rng = rng
        self._initial_configuration = config
        self._placements = {k: np.asarray(v, dtype=np.float64) for k, v in (placements or {}).items()}
        self.reset()
        self.settle(init_state)

    def init_state(self) -> dict[str, np.ndarray]:
        """The last reset's state one control step before it ended (:meth:`sim_state` then),
        from which ``reset_to(..., init_state=...)`` replays that reset's last settling step."""
        if self._before_last_settle is None:
            raise RuntimeError("no reset yet: init_state() is the state of the last reset")
        return {k: v.copy() for k, v in self._before_last_settle.items()}

    def sim_state(self) -> dict[str, np.ndarray]:
        """Everything the next steps depend on, as named float64 arrays: ``"mujoco"``, the
        simulation's integration state (MuJoCo's ``mjSTATE_INTEGRATION``: time, qpos, qvel,
        warm start, controls, applied forces, mocap, ...), and ``"controller.PART.NAME"``, the
        robosuite controllers' goals and the nullspace posture they keep from the reset
        (:data:`CONTROLLER_STATE`). Restored by :meth:`set_sim_state`, the same actions then
        give the same steps, bit for bit."""
        import mujoco

        model, data = self.sim.model._model, self.sim.data._data
        state = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_INTEGRATION))
        mujoco.mj_getState(model, data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        out = {"mujoco": state}
        for part, controller in self.robots[0].part_controllers.items():
            for name in CONTROLLER_STATE:
                if hasattr(controller, name):
                    out[f"controller.{part}.{name}"] = np.array(getattr(controller, name), dtype=np.float64)
        return out

    def set_sim_state(self, state: Mapping[str, np.ndarray]) -> None:
        """Restore a :meth:`sim_state` (``ValueError`` naming what does not fit this scene)."""
        import mujoco

        model, data = self.sim.model._model, self.sim.data._data
        if not isinstance(state, Mapping) or "mujoco" not in state:
            raise ValueError("an initial state is a mapping with 'mujoco' and 'controller.PART.NAME' arrays "
                             f"(HanoiRobosuiteEnv.sim_state()), got {type(state).__name__}")
        flat = np.asarray(state["mujoco"], dtype=np.float64)
        size = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_INTEGRATION)
        if flat.shape != (size,):
            raise ValueError(f"a simulation state of this model has {size} values (MuJoCo's integration state), "
                             f"got shape {flat.shape}")
        controllers = self.robots[0].part_controllers
        expected = {f"controller.{part}.{name}" for part, c in controllers.items() for name in CONTROLLER_STATE
                    if hasattr(c, name)}
        if set(state) - {"mujoco"} != expected:
            raise ValueError(f"an initial state of this scene has the controller arrays {sorted(expected)}, got "
                             f"{sorted(set(state) - {'mujoco'})} (written by another robosuite?)")
        mujoco.mj_setState(model, data, flat, mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(model, data)
        for key in sorted(expected):
            _, part, name = key.split(".")
            current = getattr(controllers[part], name)
            value = np.asarray(state[key], dtype=np.float64)
            if np.shape(current) != value.shape:
                raise ValueError(f"{key} has shape {np.shape(current)} here, got {value.shape}")
            setattr(controllers[part], name, value.copy())
        for controller in controllers.values():
            controller.update(force=True)  # its readings of the restored simulation

    def settle(self, init_state: Mapping[str, np.ndarray] | None = None) -> None:
        """Let the scene come to rest: ``settle_steps`` control steps of :data:`SETTLE_ACTION`.

        Blocks start 0.5 mm apart and the arm with robosuite's joint noise; without this
        the tower sinks by 1-4 mm during an episode's first steps.
        """
        for i in range(self.settle_steps):
            if i == self.settle_steps - 1:
                self._before_last_settle = self.sim_state()
                if init_state is not None:
                    self.set_sim_state(init_state)
            self.step(SETTLE_ACTION)
        if self.settle_steps == 0:  # no settling: the start is the state itself
            self._before_last_settle = self.sim_state()
            if init_state is not None:
                self.set_sim_state(init_state)
