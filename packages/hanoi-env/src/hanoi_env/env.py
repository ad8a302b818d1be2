"""``HanoiRobosuite-v0``: Towers of Hanoi with a Franka Panda in robosuite (MuJoCo).

The Gymnasium environment over :class:`hanoi_env.scene.HanoiTableEnv`.

## Action space
``Box(-1, 1, (7,), float32)``: robosuite OSC_POSE deltas ``dx, dy, dz, droll, dpitch, dyaw,
gripper`` (scaled to at most 0.05 m and 0.5 rad per step; gripper -1 open, +1 close).
Out-of-range values are clipped; a wrong shape or a NaN/inf raises ``ValueError``.

## Observation space
A flat ``Dict``: ``agentview_image`` and ``wrist_image`` (uint8, ``camera_size`` square,
upright) and ``state`` (float32 (8,): end-effector position (robosuite's ``robot0_eef_pos``, the grip
site), end-effector orientation as axis-angle (robosuite's ``robot0_eef_quat``, the hand
body, through robosuite's ``quat2axisangle`` with no sign flip: angle in [0, 2 pi],
continuous around the working pose, about (3.14, 0, 0.2) at the start), the two finger
joint positions). ``obs_mode`` says what is observed:

| ``obs_mode`` | camera images | ``state`` | privileged block poses |
|---|---|---|---|
| ``"rgb"`` (default, the evaluation mode) | yes | yes | no |
| ``"state"`` | no (nothing is rendered) | yes | yes |
| ``"rgb+state"`` | yes | yes | yes |

The privileged keys are ``block_pos`` (float32 (K, 3), world frame, zeros for absent
blocks), ``block_quat`` (float32 (K, 4), wxyz) and ``blocks_present`` (int8 (K,)), indexed
by block id - 1; K is 5 up to five blocks and ``n_blocks`` for 6 or 7
(:func:`hanoi_env.task.model_block_count`). ``cameras`` picks which images an image mode renders (default both;
``()`` none); ``"state"`` with cameras is a ``ValueError`` naming ``"rgb+state"``.
Agents are evaluated in ``"rgb"`` mode only; the privileged modes are for experts,
demonstration collection (``"rgb+state"``), RL from state and debugging.

## Rewards
``reward_mode="sparse"`` (default, the paper's): +1 for each newly completed sub-task (pick,
place) of the evaluation detector. ``"dense"``: that plus potential-based shaping,
``shaping_gamma * phi(s') - phi(s)``, with ``phi`` the moves made towards the goal plus staged
progress on the move the optimal plan makes next (reach the block, grasp it, lift it clear,
carry it over its target; 0.25 each), so only progress pays and hovering near the goal does
not; ``info["shaping_potential"]`` is ``phi`` after the step. ``"normalized_dense"``: the dense
reward / 2, clipped to [-1, 1]. Every term is in :mod:`hanoi_env.rewards`.

## Starting state
``init="tower"``: all blocks on the left area; ``init="random"``: a uniformly random valid
configuration (not the goal). Block x,y get Gaussian noise (``position_noise_std``, shared
by the blocks of one stack, truncated at 0.025 m so every start block lies within the
detector's 0.03 m ``on`` radius). ``task="move"``: one pick-and-place of the optimal solution of
the standard tower (``options["move_index"]`` or a random one). Goals and starts that
persist: ``gym.make(..., goal=G, initial=I)`` (``task="hanoi"``), each a mapping area ->
block ids bottom to top or ``"tower-left" | "tower-middle" | "tower-right"`` (every block of
the episode on that area); every reset uses them, vector-env auto-resets included. One
episode's: ``reset(options={"initial": {...}, "goal": {...}})`` (the same forms), which
override the env's for that reset only. A game towards another goal than the tower on the
right states it in ``info["prompt"]`` (:func:`hanoi_env.task.goal_prompt`: "Play Towers of
Hanoi: the green block in the middle area, the red block on the green block, ..."); the
paper's goal keeps the paper's prompt, "Play Towers of Hanoi", and so does the move task.
``reset(options={"init_state": S})`` ends the reset where the reset ``S`` was taken from
ended (``S``: a :meth:`HanoiRobosuiteEnv.init_state` of the same initial configuration, e.g.
from an init-state file: :mod:`hanoi_env.benchmark.init_states`): the same observation, and the
same actions then give the same steps, bit for bit, so a start does not depend on the
sampling code of this mujoco and robosuite. ``goal_in_obs=True`` adds the goal to the
observation: ``goal``, int8 (K,), block id - 1 -> goal area (1 left, 2 middle, 3 right;
0 absent), the whole goal since a legal stack is in size order. The arm starts at
robosuite's Panda home pose with robosuite's default joint noise (Gaussian, 0.02 rad per
joint). All of it is drawn from the reset seed. Before the
first observation the scene settles for 50 control steps (1250 physics steps of 2 ms) of
zero arm motion with the gripper opening; these are not episode steps.

## Episode end
``terminated``: success (goal configuration reached, nothing held), or an illegal move
(a block settled on a smaller one) when ``illegal_move="fail"``. ``truncated``: no
sub-task completed for ``no_progress_limit`` consecutive steps (or a ``TimeLimit``).

## Info
Each step: ``success``, ``is_success``, ``subtasks_completed``, ``subtasks_total``,
``advancement``, ``current_command``, ``violation``, ``symbolic_state``,
``steps_since_progress`` (see :mod:`hanoi_env.detector` for the progress rule) and
``termination`` (``"success"``, ``"illegal_move"``, ``"no_progress"`` or None).
Reset info: the task specification a user gives an agent (``blocks``, ``initial``,
``goal``, ``prompt``, ``task``), without detector state.

## Arguments
``n_blocks`` (1..7, default 3; the paper's sizes are 3 and 4), ``block_ids`` (ids, or
``"random"``: a random subset of size ``n_blocks`` of blocks 1-4 at each reset, all of
blocks 1..n from five blocks up), ``task``
(``"hanoi"`` or ``"move"``), ``init`` (``"tower"`` or ``"random"``),
``position_noise_std`` (0.01 m), ``camera_size`` (256), ``obs_mode`` (``"rgb"``,
``"state"`` or ``"rgb+state"``), ``render_mode`` (``"rgb_array"`` or None), ``no_progress_limit`` (750),
``illegal_move`` (``"fail"`` or ``"allow"``), ``cameras`` (which image keys an image mode
renders, default both; ``()`` renders nothing), ``visual_mesh_faces`` (face budget of the
robot's decimated visual meshes, None for the originals; see :mod:`hanoi_env.meshes`),
``goal``, ``initial`` (None, a configuration or a tower name: above), ``goal_in_obs``
(False), ``reward_mode`` (``"sparse"``, ``"dense"`` or ``"normalized_dense"``: Rewards),
``shaping_gamma`` (0.99; the dense modes' discount: set it to the learner's).
"""

from __future__ import annotations

import hashlib
import random
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from hanoi_env.headless import configure_headless_gl

configure_headless_gl()

from hanoi_env.perturbations import Perturbations, parse_perturbation  # noqa: E402
from hanoi_env.rendering import CameraRenderer  # noqa: E402
from hanoi_env.rewards import REWARD_MODES, shaping  # noqa: E402
from hanoi_env.rewards import reward as reward_of  # noqa: E402
from hanoi_env.spec import AGENTVIEW, CAMERAS, CONTROL_FREQ, check_action, check_camera_size  # noqa: E402
from hanoi_env.task import (  # noqa: E402
    AREAS,
    BASE_MODEL_BLOCKS,
    BLOCKS,
    END_TO_END_PROMPT,
    Configuration,
    InvalidConfigurationError,
    goal_prompt,
    model_block_count,
    sample_configuration,
    solve_tower,
)

__all__ = ["HanoiRobosuiteEnv"]

MAX_BLOCKS = len(BLOCKS)  # the largest n_blocks
TASKS = ("hanoi", "move")
INITS = ("tower", "random")
OBS_MODES = ("rgb", "state", "rgb+state")
PRIVILEGED_OBS_MODES = ("state", "rgb+state")  # the modes that observe the block poses
RENDER_MODES = ("rgb_array",)
ILLEGAL_MOVE_MODES = ("fail", "allow")
TOWERS = {f"tower-{a}": a for a in AREAS}
RESET_OPTIONS = ("initial", "goal", "move_index", "init_state")
# goal= / initial= names: every block stacked on one area


def goal_code(goal: Configuration, rows: int = BASE_MODEL_BLOCKS) -> np.ndarray:
    """The ``goal`` observation: int8 (rows,), block id - 1 -> its goal area (1 left, 2 middle,
    3 right; 0 absent). A legal configuration is its blocks' areas (each stack is in size
    order), so this is the whole goal."""
    code = np.zeros(rows, np.int8)
    for i, stack in enumerate(goal.stacks):
        for b in stack:
            code[b - 1] = i + 1
    return code


def _choice(name: str, value: Any, choices: Sequence[Any]) -> Any:
    if value not in choices:
        raise ValueError(f"{name}={value!r} is not valid; choose one of {list(choices)}")
    return value


class HanoiRobosuiteEnv(gym.Env):
    """Towers of Hanoi with a Franka Panda (see the module docstring)."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": list(RENDER_MODES), "render_fps": CONTROL_FREQ}

    def __init__(
        self,
        n_blocks: int = 3,
        block_ids: Sequence[int] | str | None = None,
        task: str = "hanoi",
        init: str = "tower",
        position_noise_std: float = 0.01,
        camera_size: int = 256,
        obs_mode: str = "rgb",
        render_mode: str | None = None,
        no_progress_limit: int = 750,
        illegal_move: str = "fail",
        visual_mesh_faces: int | None = 1500,
        cameras: Sequence[str] | None = None,
        goal: Configuration | Mapping[str, Sequence[int]] | str | None = None,
        initial: Configuration | Mapping[str, Sequence[int]] | str | None = None,
        goal_in_obs: bool = False,
        reward_mode: str = "sparse",
        shaping_gamma: float = 0.99,
        perturbation: str | Mapping[str, float] | None = None,
    ):
        if not isinstance(n_blocks, int | np.integer) or isinstance(n_blocks, bool) or not 1 <= n_blocks <= MAX_BLOCKS:
            raise ValueError(f"n_blocks={n_blocks!r} is not valid; choose an integer from 1 to {MAX_BLOCKS}")
        self.n_blocks = int(n_blocks)
        self.n_model_blocks = model_block_count(self.n_blocks)  # blocks in the scene, rows of the block arrays
        if block_ids is None:
            self.block_ids: tuple[int, ...] | str = tuple(range(1, self.n_blocks + 1))
        elif isinstance(block_ids, str):
            _choice("block_ids", block_ids, ["random"])
            self.block_ids = "random"
        else:
            ids = tuple(int(b) for b in block_ids)
            for b in ids:
                if not 1 <= b <= self.n_model_blocks:
                    raise ValueError(f"unknown block id {b} for n_blocks={self.n_blocks}; valid ids are "
                                     f"{list(range(1, self.n_model_blocks + 1))}")
            if len(set(ids)) != len(ids) or len(ids) != self.n_blocks:
                raise ValueError(
                    f"block_ids={list(ids)} must be {self.n_blocks} distinct ids (n_blocks={self.n_blocks})"
                )
            self.block_ids = tuple(sorted(ids))
        self.task = _choice("task", task, TASKS)
        self.init = _choice("init", init, INITS)
        if not np.isfinite(position_noise_std) or position_noise_std < 0:
            raise ValueError(f"position_noise_std={position_noise_std!r} must be a finite number >= 0")
        self.position_noise_std = float(position_noise_std)
        self.camera_size = check_camera_size(camera_size)
        self.obs_mode = _choice("obs_mode", obs_mode, OBS_MODES)
        self.render_mode = render_mode if render_mode is None else _choice("render_mode", render_mode, RENDER_MODES)
        if not isinstance(no_progress_limit, int | np.integer) or no_progress_limit < 1:
            raise ValueError(f"no_progress_limit={no_progress_limit!r} must be a positive integer")
        self.no_progress_limit = int(no_progress_limit)
        self.illegal_move = _choice("illegal_move", illegal_move, ILLEGAL_MOVE_MODES)
        self.visual_mesh_faces = visual_mesh_faces
        self.goal = self._configuration_arg("goal", goal)
        self.initial = self._configuration_arg("initial", initial)
        if self.task == "move" and (self.goal is not None or self.initial is not None):
            raise ValueError("task='move' draws each episode's initial and goal from the tower's plan; goal= and "
                             "initial= are for task='hanoi' (or give both per episode: reset(options=...))")
        if isinstance(self.goal, Configuration) and isinstance(self.initial, Configuration) \
                and self.goal.blocks != self.initial.blocks:
            raise InvalidConfigurationError(f"initial and goal hold different blocks: {list(self.initial.blocks)} "
                                            f"vs {list(self.goal.blocks)}")
        if not isinstance(goal_in_obs, bool):
            raise ValueError(f"goal_in_obs={goal_in_obs!r} must be True or False")
        self.goal_in_obs = goal_in_obs
        self.reward_mode = _choice("reward_mode", reward_mode, REWARD_MODES)
        if isinstance(shaping_gamma, bool) or not isinstance(shaping_gamma, int | float | np.floating) \
                or not 0.0 < shaping_gamma <= 1.0:
            raise ValueError(f"shaping_gamma={shaping_gamma!r} must be a number in (0, 1]: the learner's discount")
        self.shaping_gamma = float(shaping_gamma)
        self._phi = 0.0
        self.perturbation = parse_perturbation(perturbation)  # kind -> magnitude (hanoi_env.perturbations)
        self._perturbations = Perturbations(self.perturbation)
        self._steps = 0
        if cameras is None:
            cameras = () if self.obs_mode == "state" else tuple(CAMERAS)
        cameras = (cameras,) if isinstance(cameras, str) else tuple(cameras)
        for key in cameras:
            _choice("cameras entry", key, list(CAMERAS))
        if self.obs_mode == "state" and cameras:
            raise ValueError(f"obs_mode='state' renders no camera, but cameras={list(cameras)} were asked for; "
                             "use obs_mode='rgb+state' for images and the privileged block poses")
        self.cameras = tuple(k for k in CAMERAS if k in cameras)

        size = self.camera_size
        obs: dict[str, spaces.Space] = {
            key: spaces.Box(0, 255, (size, size, 3), np.uint8) for key in self.cameras
        }
        obs["state"] = spaces.Box(-np.inf, np.inf, (8,), np.float32)
        if self.privileged:
            k = self.n_model_blocks
            obs["block_pos"] = spaces.Box(-np.inf, np.inf, (k, 3), np.float32)
            obs["block_quat"] = spaces.Box(-1.0, 1.0, (k, 4), np.float32)
            obs["blocks_present"] = spaces.MultiBinary(k)
        if self.goal_in_obs:
            obs["goal"] = spaces.Box(0, len(AREAS), (self.n_model_blocks,), np.int8)
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Box(-1.0, 1.0, (7,), np.float32)

        self._scene = None  # built lazily: robosuite model compile and GL stay in the worker
        self._renderer: CameraRenderer | None = None
        self._tracker = None
        self._closed = False
        self._ended = False  # the episode terminated or was truncated (reset starts a new one)
        self._warned_after_end = False
        # True: step() goes on after the episode ended without a warning (the simulation and the
        # detector carry on), e.g. recording a demonstration to the end of its release
        self.steps_after_end = False
        self._last_frames: dict[str, np.ndarray] = {}
        self._active: tuple[int, ...] = ()
        self._task_spec: dict[str, Any] = {}
        self._goal_code = np.zeros(self.n_model_blocks, np.int8)

    # -- construction --------------------------------------------------------------------------
    @property
    def privileged(self) -> bool:
        """Whether observations carry the block poses (``obs_mode`` ``"state"`` or ``"rgb+state"``)."""
        return self.obs_mode in PRIVILEGED_OBS_MODES

    @property
    def scene(self):
        """The underlying robosuite environment (built on first use)."""
        if self._scene is None:
            from hanoi_env.scene import HanoiTableEnv

            self._scene = HanoiTableEnv(
                position_noise_std=self.position_noise_std, visual_mesh_faces=self.visual_mesh_faces,
                n_model_blocks=self.n_model_blocks, n_distractors=self._perturbations.n_distractors,
            )
        return self._scene

    def _renderer_for_scene(self) -> CameraRenderer:
        if self._renderer is None:
            sim = self.scene.sim
            self._renderer = CameraRenderer(sim.model._model, sim.data._data, self.camera_size, self.camera_size)
        return self._renderer

    # -- episode set-up ------------------------------------------------------------------------
    def _configuration_arg(self, name: str, value: Any) -> Configuration | str | None:
        """``goal=`` / ``initial=``: None, a ``TOWERS`` name, or a configuration of ``n_blocks``
        blocks (the ``block_ids`` ones, when given)."""
        if value is None:
            return None
        if isinstance(value, str):
            return _choice(name, value, list(TOWERS))
        try:
            config = Configuration.coerce(value)
        except InvalidConfigurationError as e:
            raise InvalidConfigurationError(f"{name}: {e}; or one of {list(TOWERS)}") from None
        if len(config.blocks) != self.n_blocks:
            raise InvalidConfigurationError(f"{name} holds {len(config.blocks)} blocks {list(config.blocks)}, "
                                            f"but n_blocks={self.n_blocks}")
        if self.block_ids != "random" and tuple(sorted(config.blocks)) != tuple(self.block_ids):
            raise InvalidConfigurationError(f"{name} holds blocks {sorted(config.blocks)}, but block_ids="
                                            f"{list(self.block_ids)}")
        return config

    def _draw_block_ids(self, rng: random.Random) -> tuple[int, ...]:
        if self.block_ids == "random":
            pool = list(range(1, 5)) if self.n_blocks <= 4 else list(range(1, self.n_model_blocks + 1))
            return tuple(sorted(rng.sample(pool, self.n_blocks)))
        return tuple(self.block_ids)

    def _episode_configs(self, options: Mapping[str, Any], rng: random.Random) -> tuple[Configuration, Configuration]:
        """This episode's initial and goal: ``reset``'s options, else the env's ``initial=`` /
        ``goal=``, else the task's own (``init``, the tower on the right, or a plan's move)."""
        unknown = set(options) - set(RESET_OPTIONS)
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; valid: {list(RESET_OPTIONS)}")
        initial_arg = options["initial"] if options.get("initial") is not None else self.initial
        goal_arg = options["goal"] if options.get("goal") is not None else self.goal
        initial = None if initial_arg is None or isinstance(initial_arg, str) else Configuration.coerce(initial_arg)
        goal = None if goal_arg is None or isinstance(goal_arg, str) else Configuration.coerce(goal_arg)
        if initial is not None and goal is not None:
            if initial.blocks != goal.blocks:
                raise InvalidConfigurationError(
                    f"initial and goal hold different blocks: {list(initial.blocks)} vs {list(goal.blocks)}"
                )
            return initial, goal
        ids = (initial or goal).blocks if (initial or goal) is not None else self._draw_block_ids(rng)
        if not ids:
            raise InvalidConfigurationError("a configuration needs at least one block")
        if self.task == "move" and initial_arg is None and goal_arg is None:
            plan = solve_tower(list(ids))
            k = options.get("move_index")
            k = rng.randrange(len(plan)) if k is None else int(k)
            if not 0 <= k < len(plan):
                raise ValueError(f"move_index={k} is out of range; the plan has moves 0..{len(plan) - 1}")
            config = Configuration.tower(ids, "left")
            for m in plan[:k]:
                config = config.apply(m)
            return config, config.apply(plan[k])
        if goal is None:
            goal = Configuration.tower(ids, TOWERS[_choice("goal", goal_arg, list(TOWERS))] if goal_arg else "right")
        if initial is None and initial_arg is not None:
            initial = Configuration.tower(ids, TOWERS[_choice("initial", initial_arg, list(TOWERS))])
        if initial is None:
            tower = Configuration.tower(ids, "left")
            if self.init == "tower" and tower != goal:
                initial = tower
            else:
                initial = sample_configuration(ids, rng, exclude=[goal])
        if initial == goal:
            raise InvalidConfigurationError(f"initial and goal are the same configuration {initial.to_mapping()}: "
                                            "there is nothing to play")
        return initial, goal

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self._check_open()
        super().reset(seed=seed)
        self._ended = False
        from hanoi_env.detector import ProgressTracker

        py_rng = random.Random(int(self.np_random.integers(2**63)))
        initial, goal = self._episode_configs(options or {}, py_rng)
        if max(initial.blocks) > self.n_model_blocks:
            raise InvalidConfigurationError(
                f"blocks {list(initial.blocks)} are not all in this scene: an env of n_blocks={self.n_blocks} "
                f"holds blocks 1..{self.n_model_blocks} "
                f"(block {max(initial.blocks)} needs n_blocks >= {max(initial.blocks)})")
        self._active = initial.blocks
        sc = self.scene
        self._pad_geoms = (set(sc.finger_pad_geom_ids["left"]), set(sc.finger_pad_geom_ids["right"]))
        self._geom_to_block = {g: b for b in self._active for g in sc.block_geom_ids[b]}
        from hanoi_env.scene import TABLE_TOP_Z, area_centre

        self._area_pos = {a: area_centre(a) for a in AREAS}
        # where a stack's bottom block rests on each area (blocks stand on the table; the
        # areas are visual): the dense reward's heights
        self._rest_tops = {a: np.array([p[0], p[1], TABLE_TOP_Z]) for a, p in self._area_pos.items()}
        scene_seed = int(self.np_random.integers(2**63))
        draw = None
        placements = {}
        if self._perturbations:  # its own stream, drawn after the unperturbed reset's
            draw = self._perturbations.reset(sc.sim.model._model, int(self.np_random.integers(2**63)), self._active,
                                             {b: np.array(BLOCKS[b].rgba) for b in self._active})
            placements = self._place_distractors(draw)
        self.scene.reset_to(initial, np.random.default_rng(scene_seed), (options or {}).get("init_state"), placements)
        self._steps = 0
        self._tracker = ProgressTracker(initial, goal)
        self._phi = self._potential(self._world_view()) if self.reward_mode != "sparse" else 0.0
        self._goal_code = goal_code(goal, self.n_model_blocks)
        self._task_spec = {
            "task": self.task,
            # the paper's prompt, unless a game is played towards another goal than its tower on the right
            "prompt": goal_prompt(goal) if self.task == "hanoi" else END_TO_END_PROMPT,
            "blocks": [
                {"id": b, "name": BLOCKS[b].name, "colour": BLOCKS[b].colour, "half_size": BLOCKS[b].half_size}
                for b in self._active
            ],
            "initial": initial.to_mapping(),
            "goal": goal.to_mapping(),
        }
        info = dict(self._task_spec)
        if draw is not None:
            info["perturbation"] = draw.to_info()
        return self._observation(), info

    def _place_distractors(self, draw) -> dict[str, np.ndarray]:
        """The drawn distractors' poses, their colours set in the model."""
        from hanoi_env.scene import TABLE_OFFSET

        sc = self.scene
        model = sc.sim.model._model
        out = {}
        for d in draw.distractors:
            obj = sc.distractors[d["index"]]
            for g in obj.visual_geoms:
                model.geom_rgba[sc.sim.model.geom_name2id(g)] = [*d["rgb"], 1.0]
            x, y, z = d["pos"]
            out[obj.name] = np.array([TABLE_OFFSET[0] + x, TABLE_OFFSET[1] + y, z + 0.0005, 1.0, 0.0, 0.0, 0.0])
        return out

    # -- stepping ---------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("this environment is closed: make a new one (gym.make) instead of reusing it")

    def step(self, action):
        self._check_open()
        if self._tracker is None:
            raise RuntimeError("call reset() before step()")
        if self._ended and not self._warned_after_end and not self.steps_after_end:
            self._warned_after_end = True  # once per environment, as Gymnasium's own checker does
            gym.logger.warn("step() called after the episode ended (terminated or truncated): the results are "
                            "undefined; call reset() to start a new episode")
        a = np.clip(check_action(action), -1.0, 1.0)
        event = None
        if self._perturbations:
            p = self._perturbations
            a = p.noisy_action(a)
            grasped = self._grasped_blocks()
            pushed = p.push_target(self._steps, self._tracker.config, grasped)
            if pushed is not None:
                self._add_block_velocity(pushed, p.push_velocity())
                event = {"kind": "push", "block": pushed, "step": self._steps}  # 0-based
            knocked = p.knock_target(self._steps, grasped)
            if knocked is not None:
                self._add_block_velocity(knocked, p.knock_velocity())
                event = {"kind": "knock", "block": knocked, "step": self._steps}
            a = p.knocked_action(self._steps, a)
        self.scene.step(a)
        self._steps += 1
        view = self._world_view()
        gained = self._tracker.update(view)
        info = self._tracker.info()
        if event is not None:
            info["perturbation_event"] = event
        reward = float(gained)
        if self.reward_mode != "sparse":
            phi_before, self._phi = self._phi, self._potential(view)
            reward = reward_of(self.reward_mode, gained, phi_before, self._phi, self.shaping_gamma)
            info["shaping_potential"] = self._phi
        violated = info["violation"] is not None and self.illegal_move == "fail"
        terminated = bool(info["success"] or violated)
        truncated = bool(not terminated and self._tracker.steps_since_progress >= self.no_progress_limit)
        info["termination"] = (
            "success" if info["success"] else "illegal_move" if violated else "no_progress" if truncated else None
        )
        self._ended = self._ended or terminated or truncated
        return self._observation(), reward, terminated, truncated, info

    def _potential(self, view) -> float:
        """The dense reward's potential ``phi`` of the current state: the moves done towards the
        goal plus the next move's stages (:mod:`hanoi_env.rewards`)."""
        t = self._tracker
        stages = shaping(t.next_move(), t.config, self.scene.sim.data.site_xpos[self.scene.eef_site_id],
                         view.block_pos, view.grasped, self._rest_tops)
        return float(t.d0 - t.distance(t.config)) + stages

    def _world_view(self):
        from hanoi_env.detector import WorldView

        sc = self.scene
        data = sc.sim.data
        fingers = self._finger_qpos()
        pos = {b: np.array(data.body_xpos[sc.block_body_ids[b]]) for b in self._active}
        speed = {}
        for b in self._active:
            jnt = sc.blocks[b].joints[0]
            speed[b] = float(np.linalg.norm(data.get_joint_qvel(jnt)[:3]))
        return WorldView(
            block_pos=pos,
            block_speed=speed,
            area_pos=self._area_pos,
            grasped=frozenset(self._grasped_blocks()),
            finger_gap=float(fingers[0] - fingers[1]),
        )

    def grasped_blocks(self) -> set[int]:
        """Blocks touched by both finger pads now (privileged: for experts and training labels)."""
        return self._grasped_blocks()

    def _add_block_velocity(self, block: int, velocity: np.ndarray) -> None:
        jnt = self.scene.blocks[block].joints[0]
        qvel = np.array(self.scene.sim.data.get_joint_qvel(jnt))
        qvel[:3] += velocity
        self.scene.sim.data.set_joint_qvel(jnt, qvel)

    def _grasped_blocks(self) -> set[int]:
        """Blocks touched by both finger pads (one pass over the contact list)."""
        sc = self.scene
        data = sc.sim.data._data
        left, right = self._pad_geoms
        geom_to_block = self._geom_to_block
        touching: dict[int, set[str]] = {}
        for i in range(data.ncon):
            c = data.contact[i]
            for g, other in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
                b = geom_to_block.get(other)
                if b is not None and (g in left or g in right):
                    touching.setdefault(b, set()).add("l" if g in left else "r")
        return {b for b, sides in touching.items() if sides == {"l", "r"}}

    def _finger_qpos(self) -> np.ndarray:
        sc = self.scene
        return np.array(sc.sim.data.qpos[sc.gripper_qpos_idx])

    # -- observations ---------------------------------------------------------------------
    def _proprio(self) -> np.ndarray:
        """``state``: as robosuite's ``robot0_eef_pos``, ``robot0_eef_quat`` through
        ``quat2axisangle`` (the paper's runner and openpi's LIBERO example), finger joints."""
        from robosuite.utils.transform_utils import convert_quat, quat2axisangle

        sc = self.scene
        data = sc.sim.data
        pos = np.array(data.site_xpos[sc.eef_site_id])
        quat_xyzw = convert_quat(np.array(data.body_xquat[sc.eef_body_id]), to="xyzw")
        return np.concatenate([pos, quat2axisangle(quat_xyzw), self._finger_qpos()]).astype(np.float32)

    def _observation(self) -> dict[str, np.ndarray]:
        renderer = self._renderer_for_scene() if self.cameras else None
        if renderer is not None and self._perturbations.dirty_textures:
            renderer.upload_textures(self._perturbations.dirty_textures)
            self._perturbations.dirty_textures.clear()
        obs: dict[str, np.ndarray] = {}
        for key in self.cameras:
            obs[key] = renderer.render(CAMERAS[key])  # type: ignore[union-attr]
        self._last_frames = obs
        obs = dict(obs)
        obs["state"] = self._proprio()
        if self.privileged:
            sc = self.scene
            data = sc.sim.data
            k = self.n_model_blocks
            bp = np.zeros((k, 3), np.float32)
            bq = np.zeros((k, 4), np.float32)
            present = np.zeros(k, np.int8)
            for b in self._active:
                bp[b - 1] = data.body_xpos[sc.block_body_ids[b]]
                bq[b - 1] = data.body_xquat[sc.block_body_ids[b]]
                present[b - 1] = 1
            obs.update(block_pos=bp, block_quat=bq, blocks_present=present)
        if self.goal_in_obs:
            obs["goal"] = self._goal_code.copy()
        if self._perturbations:
            obs = self._perturbations.noisy_observation(obs)
        return obs

    def sim_state(self) -> dict[str, np.ndarray]:
        """The state the next steps depend on, as named arrays (MuJoCo's integration state and
        the robosuite controllers' goals: :meth:`hanoi_env.scene.HanoiTableEnv.sim_state`)."""
        return self.scene.sim_state()

    def init_state(self) -> dict[str, np.ndarray]:
        """The last reset's start, to replay with ``reset(options={"init_state": ...})`` (same
        initial and goal), as LIBERO's init-state files do (:mod:`hanoi_env.benchmark.init_states`):
        the :meth:`sim_state` one settling step before the reset ended; the replay runs that
        step again, so it ends with the same state and observation, bit for bit."""
        return self.scene.init_state()

    def observe(self) -> dict[str, np.ndarray]:
        """The observation of the current state, as ``reset`` and ``step`` return it, without
        stepping (rendering only reads the simulation)."""
        if self._tracker is None:
            raise RuntimeError("call reset() before observe()")
        return self._observation()

    def physics_fingerprint(self, block_ids: Sequence[int] | None = None) -> dict[str, Any]:
        """A digest of the full physics state (``sha256``: the first 16 hex digits of the SHA-256
        of ``qpos`` rounded to 1e-9) and the positions of ``block_ids`` (default the episode's
        blocks) rounded to 10 µm: what two runs compare to know they start from the same state."""
        data = self.scene.sim.data
        qpos = np.round(np.asarray(data.qpos, dtype=np.float64), 9) + 0.0  # + 0.0: no negative zeros
        ids = self._active if block_ids is None else block_ids
        blocks = {str(b): [round(float(v), 5) for v in data.body_xpos[self.scene.block_body_ids[b]]] for b in ids}
        return {"sha256": hashlib.sha256(qpos.tobytes()).hexdigest()[:16], "block_pos": blocks}

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if AGENTVIEW not in self._last_frames:
            return self._renderer_for_scene().render("agentview")
        return self._last_frames[AGENTVIEW]

    def close(self):
        """Free the simulation and the GL context; the environment refuses ``reset`` and
        ``step`` afterwards (make a new one)."""
        self._closed = True
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._scene is not None:
            self._scene.close()
            self._scene = None
