"""Scripted grasp-and-place expert, driven through the agents' OSC_POSE action interface.

It reads privileged block poses (``obs_mode="state"`` or ``"rgb+state"``) and follows an optimal plan of
:mod:`hanoi_env.task` from the episode's initial to its goal configuration. Each move is
two sub-tasks:

- pick: rise to a safe height, centre over the block, open, descend while tracking x,y,
  close, lift;
- place: rise, move over the target area or block, descend until the block rests on it,
  open, retract upwards.

Every action comes with an :class:`ExpertAnnotation` (sub-task index, move index,
command, phase), so callers know where each sub-task begins and ends in the step stream;
:attr:`ScriptedExpert.move_log` records the symbolic state before and after each move.

Usage::

    env = gym.make("HanoiRobosuite-v0", obs_mode="state")
    obs, info = env.reset(seed=0)
    expert = ScriptedExpert.from_reset_info(info)
    while not expert.done:
        action = expert.act(obs)
        obs, reward, terminated, truncated, step_info = env.step(action)
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hanoi_env.spec import (
    ACTION_SIZE,
    EEF_AXIS_ANGLE,
    EEF_POS,
    GRIPPER,
    GRIPPER_CLOSE,
    GRIPPER_OPEN,
)
from hanoi_env.task import AREAS, BLOCKS, Configuration, Move, solve

__all__ = ["ExpertAnnotation", "ExpertConfig", "MoveRecord", "ScriptedExpert"]

# Area centres (world frame, top surface), kept in sync with hanoi_env.scene (tested).
_AREA_XY = {"left": (0.0, -0.18), "middle": (0.0, 0.02), "right": (0.0, 0.22)}
_TABLE_TOP_Z = 0.8
_AREA_TOP_Z = _TABLE_TOP_Z + 0.001


@dataclass(frozen=True)
class ExpertConfig:
    """Gains and tolerances of the scripted controller (metres, steps)."""

    safe_height: float = 0.16  # above the table top, for transit (raised over tall stacks)
    stack_clearance: float = 0.03  # between the held block and the tallest stack in transit
    max_step: float = 0.6  # largest |action| component for translation
    gain: float = 12.0  # action per metre of error (before clipping)
    xy_tolerance: float = 0.004  # "over(gripper, x)"
    z_tolerance: float = 0.004
    grasp_depth: float = 0.006  # how far below the block centre the grip site goes
    open_steps: int = 8
    close_steps: int = 10
    release_steps: int = 8
    place_clearance: float = 0.004  # gap left under the held block before release
    orientation_gain: float = 2.0
    phase_timeout: int = 150  # steps before a phase gives up and moves on
    settle_steps: int = 10  # hold still after the last move, so the detector sees the blocks at rest


@dataclass(frozen=True)
class ExpertAnnotation:
    """Where an action sits in the plan."""

    subtask_index: int  # 0-based over the 2 * len(plan) sub-tasks
    move_index: int
    kind: str  # "pick" | "place"
    command: str
    phase: str  # e.g. "rise", "over", "open", "descend", "close", "lift", "release", "retract"


@dataclass
class MoveRecord:
    """One executed move, with the symbolic states around it and its step span."""

    move_index: int
    move: Move
    before: Configuration
    after: Configuration
    pick_steps: tuple[int, int] = (0, 0)  # [start, end) in the expert's step count
    place_steps: tuple[int, int] = (0, 0)


@dataclass
class ScriptedExpert:
    """Pick-and-place expert for one episode (create one per reset)."""

    initial: Configuration
    goal: Configuration
    config: ExpertConfig = field(default_factory=ExpertConfig)

    def __post_init__(self) -> None:
        self.plan: list[Move] = solve(self.initial, self.goal)
        self.move_log: list[MoveRecord] = []
        self.steps = 0
        self.annotation: ExpertAnnotation | None = None
        self._obs: Mapping[str, np.ndarray] | None = None
        self._down: np.ndarray | None = None  # gripper orientation to hold (axis-angle)
        self._gripper = GRIPPER_OPEN
        self._program = self._run()
        self.done = not self.plan

    @classmethod
    def from_reset_info(cls, info: Mapping[str, Any], config: ExpertConfig | None = None) -> ScriptedExpert:
        """Build from ``HanoiRobosuite-v0``'s reset info (initial and goal configurations)."""
        return cls(
            Configuration.from_mapping(info["initial"]),
            Configuration.from_mapping(info["goal"]),
            config or ExpertConfig(),
        )

    # -- public ---------------------------------------------------------------------------
    def act(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """The next action for ``obs`` (needs ``state`` and ``block_pos``)."""
        if "block_pos" not in obs:
            raise ValueError("the scripted expert needs privileged block poses: make the env with obs_mode='state' "
                             "(or 'rgb+state' for images too)")
        self._obs = obs
        if self._down is None:
            self._down = np.asarray(obs["state"][EEF_AXIS_ANGLE], dtype=np.float64).copy()
        try:
            action = next(self._program)
        except StopIteration:
            self.done = True
            action = self._hold()
        self.steps += 1
        return action

    # -- geometry helpers -------------------------------------------------------------------
    @property
    def _eef(self) -> np.ndarray:
        assert self._obs is not None
        return np.asarray(self._obs["state"][EEF_POS], dtype=np.float64)

    def _block(self, b: int) -> np.ndarray:
        assert self._obs is not None
        return np.asarray(self._obs["block_pos"][b - 1], dtype=np.float64)

    def _orientation_action(self) -> np.ndarray:
        assert self._obs is not None and self._down is not None
        from scipy.spatial.transform import Rotation

        cur = Rotation.from_rotvec(np.asarray(self._obs["state"][EEF_AXIS_ANGLE], dtype=np.float64))
        err = (Rotation.from_rotvec(self._down) * cur.inv()).as_rotvec()
        return np.clip(self.config.orientation_gain * err / 0.5, -1.0, 1.0)

    def _toward(self, target: np.ndarray, max_step: float | None = None) -> np.ndarray:
        err = target - self._eef
        lim = self.config.max_step if max_step is None else max_step
        a = np.zeros(ACTION_SIZE)
        a[:3] = np.clip(self.config.gain * err, -lim, lim)
        a[3:6] = self._orientation_action()
        a[GRIPPER] = self._gripper
        return a.astype(np.float32)

    def _hold(self) -> np.ndarray:
        return self._toward(self._eef.copy())

    def _support_top(self, target: str | int) -> np.ndarray:
        if isinstance(target, str):
            x, y = _AREA_XY[target]
            return np.array([x, y, _AREA_TOP_Z])
        p = self._block(target)
        return np.array([p[0], p[1], p[2] + BLOCKS[target].half_size])

    def _safe_z(self, state: Configuration, held: int) -> float:
        """Transit height of the grip site: the held block clears every stack."""
        tallest = max(
            (self._block(b)[2] + BLOCKS[b].half_size for b in state.blocks if b != held), default=_TABLE_TOP_Z
        )
        held_below_grip = 2 * BLOCKS[held].half_size
        return max(_TABLE_TOP_Z + self.config.safe_height, tallest + held_below_grip + self.config.stack_clearance)

    # -- the program ------------------------------------------------------------------------
    def _reach(self, target_fn, tol_xy: float, tol_z: float, max_step: float | None = None) -> Iterator[np.ndarray]:
        for _ in range(self.config.phase_timeout):
            target = target_fn()
            err = target - self._eef
            if np.hypot(err[0], err[1]) < tol_xy and abs(err[2]) < tol_z:
                return
            yield self._toward(target, max_step)

    def _wait(self, n: int) -> Iterator[np.ndarray]:
        for _ in range(n):
            yield self._hold()

    def _annotate(self, i: int, move: Move, kind: str, phase: str) -> None:
        cmd = move.pick_command() if kind == "pick" else move.place_command()
        self.annotation = ExpertAnnotation(2 * i + (kind == "place"), i, kind, cmd, phase)

    def _run(self) -> Iterator[np.ndarray]:
        state = self.initial
        for i, move in enumerate(self.plan):
            record = MoveRecord(i, move, state, state.apply(move))
            yield from self._execute(record)
            state = record.after
        if self.plan and self.annotation is not None:
            last = self.plan[-1]
            self._annotate(len(self.plan) - 1, last, "place", "settle")
            yield from self._wait(self.config.settle_steps)
        self.annotation = None

    def _execute(self, record: MoveRecord) -> Iterator[np.ndarray]:
        """Pick then place for one move of the plan."""
        c = self.config
        i, move = record.move_index, record.move
        b = move.block
        safe_z = self._safe_z(record.before, b)
        start = self.steps
        # ---- pick
        self._annotate(i, move, "pick", "rise")
        yield from self._reach(lambda: np.array([*self._eef[:2], safe_z]), 1.0, 0.02)
        self._annotate(i, move, "pick", "over")
        yield from self._reach(lambda: np.array([*self._block(b)[:2], safe_z]), c.xy_tolerance, 0.02)
        self._annotate(i, move, "pick", "open")
        self._gripper = GRIPPER_OPEN
        for _ in range(c.open_steps):
            yield self._toward(np.array([*self._block(b)[:2], safe_z]))
        self._annotate(i, move, "pick", "descend")
        def grasp_target() -> np.ndarray:
            p = self._block(b)
            return np.array([p[0], p[1], p[2] - c.grasp_depth])

        yield from self._reach(grasp_target, c.xy_tolerance, c.z_tolerance)
        self._annotate(i, move, "pick", "close")
        self._gripper = GRIPPER_CLOSE
        for _ in range(c.close_steps):
            yield self._toward(grasp_target())
        offset = self._eef - self._block(b)  # grip site relative to the held block
        self._annotate(i, move, "pick", "lift")
        yield from self._reach(lambda: np.array([*self._eef[:2], safe_z]), 1.0, 0.01)
        record.pick_steps = (start, self.steps)
        # ---- place
        start = self.steps
        onto: str | int = move.onto if move.onto is not None else move.target
        self._annotate(i, move, "place", "over")
        yield from self._reach(
            lambda: np.array([*(self._support_top(onto)[:2] + offset[:2]), safe_z]), c.xy_tolerance, 0.02
        )
        self._annotate(i, move, "place", "descend")
        h = BLOCKS[b].half_size

        def rest_target() -> np.ndarray:
            top = self._support_top(onto)
            return np.array([top[0] + offset[0], top[1] + offset[1], top[2] + h + c.place_clearance + offset[2]])

        yield from self._reach(rest_target, c.xy_tolerance, c.z_tolerance, max_step=0.4)
        # The block rests on its target: the move is logged now, because an env may
        # end the episode (success) as soon as the gripper lets go; the release and
        # retract steps below still extend its step span.
        record.place_steps = (start, self.steps + 1)
        self.move_log.append(record)
        self._annotate(i, move, "place", "release")
        self._gripper = GRIPPER_OPEN
        for _ in range(c.release_steps):
            yield self._toward(rest_target())
            record.place_steps = (start, self.steps)
        self._annotate(i, move, "place", "retract")
        for a in self._reach(lambda: np.array([*self._eef[:2], safe_z]), 1.0, 0.02):
            yield a
            record.place_steps = (start, self.steps)


# Keep the area table honest against the scene definition.
assert set(_AREA_XY) == set(AREAS)
