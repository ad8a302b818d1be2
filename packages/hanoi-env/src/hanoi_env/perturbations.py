"""Perturbations: the same games under shifted cameras, light, textures, distractors, pushes and knocks.

``gym.make("HanoiRobosuite-v0", perturbation="camera")`` (or a mapping kind -> magnitude,
``{"camera": 1.0, "light": 0.5}``) perturbs every episode; magnitude 1.0 is the unit below,
0 is off. Each reset draws the perturbation from its own generator, seeded from the reset
seed after everything the unperturbed reset draws, so the unperturbed env is unchanged bit
for bit and a perturbed episode is the unperturbed one plus the perturbation. What was drawn
is in the reset info (``info["perturbation"]``); a push or a knock is also in the info of its
step (``info["perturbation_event"]``).

What magnitude 1.0 means, kind by kind:

- ``camera``: the agentview mount moved up to 2 cm and turned up to 3 degrees (uniform
  direction and axis); the wrist camera 5 mm, 2 degrees.
- ``light``: the light direction turned up to 20 degrees; diffuse intensity x U(0.7, 1.3);
  colour x U(0.85, 1.15) per channel.
- ``texture``: the table top a seeded random two-tone pattern; the area frames a random grey
  level and opacity (0.15-0.5).
- ``shade``: each block's disc colour turned up to 3 OpenCV hue units (6 degrees), its
  saturation x U(0.8, 1).
- ``distractors``: 3 objects (boxes and cylinders, 1.5-2.5 cm wide, each in a colour of the
  blocks' palette) on the table, away from the areas.
- ``action_noise``: Gaussian noise of std 0.05 (action units) on each arm delta; the gripper
  command untouched.
- ``obs_noise``: Gaussian noise of std 4 (of 255) on every image pixel, 1 mm on the eef
  position, 0.01 rad on its axis-angle.
- ``push``: once, at a step drawn from 100-1000, the top block of a random stack (never a
  held one) gets a horizontal velocity of 1 m/s.
- ``knock``: once, at the first step from a step drawn from 100-1000 on at which a block is
  held, the gripper is forced open for 10 steps (0.5 s; the agent's gripper command is
  overridden) and the held block gets a horizontal velocity of 0.3 m/s.

Magnitudes scale the unit linearly (a count, for ``distractors``, is rounded). Model
changes (cameras, lights, materials, textures) are undone at the next reset, so one env
can mix perturbed and unperturbed episodes only through a new env: the perturbation is an
argument of the env, recorded by the harness in every results header.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hanoi_env import spec
from hanoi_env.spec import CAMERAS, EEF_AXIS_ANGLE, EEF_POS, GRIPPER, GRIPPER_OPEN

__all__ = ["KINDS", "MODEL_KINDS", "PerturbationDraw", "Perturbations", "parse_perturbation"]

KINDS = ("camera", "light", "texture", "shade", "distractors", "action_noise", "obs_noise", "push", "knock")
MODEL_KINDS = ("distractors",)  # kinds that add bodies to the simulation model
MAX_MAGNITUDE = 3.0

AGENTVIEW, WRIST = CAMERAS[spec.AGENTVIEW], CAMERAS[spec.WRIST]  # MuJoCo camera names
CAMERA_SHIFT = {AGENTVIEW: (0.02, 3.0), WRIST: (0.005, 2.0)}  # (metres, degrees) at magnitude 1
LIGHT_TURN_DEG, LIGHT_INTENSITY, LIGHT_TINT = 20.0, 0.3, 0.15
HUE_TURN, SATURATION_DROP = 3.0, 0.2  # OpenCV hue units (0-180), fraction
DISTRACTORS = 3
# the distractor bodies' shapes and half-sizes (m), slot by slot: the model has fixed bodies,
# a draw picks their places and colours
DISTRACTOR_SLOTS = (("box", 0.0125), ("cylinder", 0.01), ("box", 0.0085), ("cylinder", 0.0125), ("box", 0.01),
                    ("cylinder", 0.0085), ("box", 0.0115), ("cylinder", 0.0115), ("box", 0.0075))
ACTION_NOISE_STD = 0.05
PIXEL_NOISE_STD, EEF_NOISE_STD, ORI_NOISE_STD = 4.0, 0.001, 0.01
PUSH_STEPS, PUSH_SPEED = (100, 1000), 1.0  # step range, m/s
KNOCK_STEPS, KNOCK_SPEED, KNOCK_OPEN_STEPS = (100, 1000), 0.3, 10  # step range, m/s, steps the gripper is held open


def parse_perturbation(value: str | Mapping[str, float] | None) -> dict[str, float]:
    """``None``, a kind name (magnitude 1) or a mapping kind -> magnitude, checked: the kinds
    with a magnitude above 0, in :data:`KINDS` order (``ValueError`` naming the valid ones)."""
    if value is None:
        return {}
    if isinstance(value, str):
        value = {value: 1.0}
    if not isinstance(value, Mapping):
        raise ValueError(f"perturbation={value!r} must be None, a kind or a mapping kind -> magnitude; "
                         f"kinds: {list(KINDS)}")
    unknown = sorted(set(value) - set(KINDS))
    if unknown:
        raise ValueError(f"unknown perturbation kind(s) {unknown}; choose from {list(KINDS)}")
    out = {}
    for kind in KINDS:
        if kind not in value:
            continue
        m = value[kind]
        if isinstance(m, bool) or not isinstance(m, int | float) or not np.isfinite(m) or not 0 <= m <= MAX_MAGNITUDE:
            raise ValueError(f"perturbation {kind!r} magnitude {m!r} must be a number from 0 to {MAX_MAGNITUDE}")
        if m > 0:
            out[kind] = float(m)
    return out


def _unit_vector(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _axis_angle_quat(axis: np.ndarray, degrees: float) -> np.ndarray:
    half = np.deg2rad(degrees) / 2
    return np.concatenate([[np.cos(half)], np.sin(half) * axis])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


@dataclass
class PerturbationDraw:
    """What one reset drew (JSON-able through :meth:`to_info`)."""

    magnitudes: dict[str, float]
    cameras: dict[str, dict[str, list[float]]] = field(default_factory=dict)  # name -> shift (m), turn (axis, deg)
    light: dict[str, Any] = field(default_factory=dict)
    texture: dict[str, Any] = field(default_factory=dict)
    shade: dict[int, dict[str, float]] = field(default_factory=dict)  # block -> hue turn, saturation factor
    distractors: list[dict[str, Any]] = field(default_factory=list)
    push_step: int | None = None
    knock_step: int | None = None  # the knock hits the first held block from this step on
    seed: int | None = None

    def to_info(self) -> dict[str, Any]:
        out: dict[str, Any] = {"magnitudes": dict(self.magnitudes), "seed": self.seed}
        for key in ("cameras", "light", "texture", "distractors"):
            if getattr(self, key):
                out[key] = getattr(self, key)
        if self.shade:
            out["shade"] = {str(b): v for b, v in self.shade.items()}
        if self.push_step is not None:
            out["push_step"] = self.push_step
        if self.knock_step is not None:
            out["knock_step"] = self.knock_step
        return out


class Perturbations:
    """Draws and applies an env's perturbations (:class:`hanoi_env.env.HanoiRobosuiteEnv` owns one)."""

    def __init__(self, magnitudes: Mapping[str, float]):
        self.magnitudes = dict(magnitudes)
        self._saved: dict[str, np.ndarray] | None = None
        self.draw: PerturbationDraw | None = None
        self._rng: np.random.Generator | None = None
        self._pushed = False
        self._knock_until: int | None = None  # the gripper is forced open before this step
        self.dirty_textures: set[int] = set()  # changed in the model since the renderer's last upload
        self._changed_textures: set[int] = set()  # differ from the model's originals

    def __bool__(self) -> bool:
        return bool(self.magnitudes)

    @property
    def n_distractors(self) -> int:
        """Bodies the scene adds for the ``distractors`` kind."""
        m = self.magnitudes.get("distractors", 0.0)
        return min(len(DISTRACTOR_SLOTS), max(1, round(DISTRACTORS * m))) if m else 0

    # -- reset ---------------------------------------------------------------------------------
    def reset(self, model, seed: int, active: tuple[int, ...],
              block_colours: Mapping[int, np.ndarray]) -> PerturbationDraw:
        """Undo the last draw's model changes, draw anew from ``seed`` and apply the model-side
        kinds (cameras, light, table and frames, block discs) to ``model`` (an ``MjModel``)."""
        self._save_or_restore(model)
        rng = np.random.default_rng(seed)
        self._rng = np.random.default_rng(rng.integers(2**63))  # the per-step noise stream
        self._pushed = False
        self._knock_until = None
        d = PerturbationDraw(dict(self.magnitudes), seed=int(seed))
        m = self.magnitudes
        if "camera" in m:
            for name, (metres, degrees) in CAMERA_SHIFT.items():
                shift = _unit_vector(rng) * metres * m["camera"] * rng.uniform(0.5, 1.0)
                axis, turn = _unit_vector(rng), degrees * m["camera"] * rng.uniform(0.5, 1.0)
                d.cameras[name] = {"shift_m": shift.round(6).tolist(), "axis": axis.round(6).tolist(),
                                   "turn_deg": round(float(turn), 4)}
        if "light" in m:
            axis = _unit_vector(rng)
            d.light = {"axis": axis.round(6).tolist(),
                       "turn_deg": round(float(LIGHT_TURN_DEG * m["light"] * rng.uniform(0.5, 1.0)), 4),
                       "intensity": round(float(1 + LIGHT_INTENSITY * m["light"] * rng.uniform(-1, 1)), 4),
                       "tint": (1 + LIGHT_TINT * m["light"] * rng.uniform(-1, 1, 3)).round(4).tolist()}
        if "texture" in m:
            base = rng.uniform(0.35, 0.95, 3)
            d.texture = {"table_rgb1": base.round(4).tolist(),
                         "table_rgb2": np.clip(base * rng.uniform(0.6, 0.9), 0, 1).round(4).tolist(),
                         "cells": int(rng.integers(4, 17)),
                         "frame_grey": round(float(rng.uniform(0.4, 0.95)), 4),
                         "frame_alpha": round(float(rng.uniform(0.15, 0.5)), 4),
                         "magnitude": m["texture"]}
        if "shade" in m:
            for b in active:
                d.shade[b] = {"hue_turn": round(float(HUE_TURN * m["shade"] * rng.uniform(-1, 1)), 4),
                              "saturation": round(float(1 - SATURATION_DROP * m["shade"] * rng.uniform(0, 1)), 4)}
        if "distractors" in m:
            for i in range(self.n_distractors):
                d.distractors.append(self._draw_distractor(rng, i, block_colours))
        if "push" in m:
            d.push_step = int(rng.integers(PUSH_STEPS[0], PUSH_STEPS[1] + 1))
        if "knock" in m:
            d.knock_step = int(rng.integers(KNOCK_STEPS[0], KNOCK_STEPS[1] + 1))
        self.draw = d
        self._apply_model(model, d, block_colours)
        return d

    def _save_or_restore(self, model) -> None:
        keys = ("cam_pos", "cam_quat", "light_dir", "light_diffuse", "geom_rgba", "tex_data")  # what draws change
        if self._saved is None:
            self._saved = {k: np.array(getattr(model, k)).copy() for k in keys}
        else:
            for k, v in self._saved.items():
                getattr(model, k)[...] = v
            self.dirty_textures |= self._changed_textures
            self._changed_textures = set()

    @staticmethod
    def _draw_distractor(rng: np.random.Generator, i: int, block_colours: Mapping[int, np.ndarray]) -> dict[str, Any]:
        # on the table, outside every area frame (x within the table's front half and back
        # edge, y between or beside the areas)
        from hanoi_env.scene import AREA_CENTRES_TABLE, TABLE_TOP_Z

        colours = [np.asarray(c, float) for _, c in sorted(block_colours.items())]
        for _ in range(1000):
            x, y = rng.uniform(-0.25, 0.25), rng.uniform(-0.35, 0.35)
            if all(abs(x - ax) > 0.14 or abs(y - ay) > 0.09 for ax, ay in AREA_CENTRES_TABLE.values()):
                break
        shape, half = DISTRACTOR_SLOTS[i]
        return {"index": i, "shape": shape, "half_size": half,
                "pos": [round(float(x), 5), round(float(y), 5), round(TABLE_TOP_Z + half, 5)],
                "rgb": colours[int(rng.integers(len(colours)))][:3].round(4).tolist()}

    def _apply_model(self, model, d: PerturbationDraw, block_colours: Mapping[int, np.ndarray]) -> None:
        import mujoco

        for name, c in d.cameras.items():
            cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
            model.cam_pos[cid] = model.cam_pos[cid] + np.array(c["shift_m"])
            turn = _axis_angle_quat(np.array(c["axis"]), c["turn_deg"])
            q = _quat_mul(turn, np.array(model.cam_quat[cid]))
            model.cam_quat[cid] = q / np.linalg.norm(q)
        if d.light:
            turn = _axis_angle_quat(np.array(d.light["axis"]), d.light["turn_deg"])
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, turn)
            for i in range(model.nlight):
                model.light_dir[i] = rot.reshape(3, 3) @ model.light_dir[i]
                model.light_diffuse[i] = np.clip(
                    model.light_diffuse[i] * d.light["intensity"] * np.array(d.light["tint"]), 0, 1)
        if d.texture:
            self._retexture_table(model, d.texture)
            for i in range(model.ngeom):
                name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i) or ""
                if name.startswith("area_"):
                    g = d.texture["frame_grey"]
                    model.geom_rgba[i] = [g, g, g, d.texture["frame_alpha"]]
        for b, s in d.shade.items():
            self._reshade_block(model, b, s)

    @staticmethod
    def _texture_id(model, name: str) -> int:
        import mujoco

        tid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXTURE, name)
        if tid < 0:
            raise RuntimeError(f"the scene has no texture {name!r}")
        return tid

    def _retexture_table(self, model, t: Mapping[str, Any]) -> None:
        """The table's ceramic cube texture replaced, in place, by a two-tone checker."""
        tid = self._texture_id(model, "tex-ceramic")
        w, h, nc = int(model.tex_width[tid]), int(model.tex_height[tid]), int(model.tex_nchannel[tid])
        adr = int(model.tex_adr[tid])
        ys, xs = np.mgrid[0:h, 0:w]
        cell = max(1, w // t["cells"])
        checker = ((xs // cell + ys // cell) % 2).astype(bool)
        rgb = np.where(checker[..., None], np.array(t["table_rgb1"]), np.array(t["table_rgb2"]))
        img = np.round(rgb * 255).astype(np.uint8)
        if nc == 4:
            img = np.concatenate([img, np.full((h, w, 1), 255, np.uint8)], axis=2)
        model.tex_data[adr: adr + w * h * nc] = img.reshape(-1)
        self.dirty_textures.add(tid)
        self._changed_textures.add(tid)

    def _reshade_block(self, model, block: int, s: Mapping[str, float]) -> None:
        """The block's face texture with its disc colour turned in hue and desaturated."""
        import cv2

        tid = self._texture_id(model, f"block{block}_tex")
        w, h, nc = int(model.tex_width[tid]), int(model.tex_height[tid]), int(model.tex_nchannel[tid])
        adr = int(model.tex_adr[tid])
        img = np.array(model.tex_data[adr: adr + w * h * nc], np.uint8).reshape(h, w, nc)
        hsv = cv2.cvtColor(np.ascontiguousarray(img[..., :3]), cv2.COLOR_RGB2HSV).astype(np.float64)
        disc = hsv[..., 1] >= 110  # the coloured disc (the face is black, the digit white or black)
        hsv[..., 0] = np.where(disc, np.mod(hsv[..., 0] + s["hue_turn"], 180), hsv[..., 0])
        hsv[..., 1] = np.where(disc, hsv[..., 1] * s["saturation"], hsv[..., 1])
        rgb = cv2.cvtColor(np.clip(np.round(hsv), 0, 255).astype(np.uint8), cv2.COLOR_HSV2RGB)
        img[..., :3] = rgb
        model.tex_data[adr: adr + w * h * nc] = img.reshape(-1)
        self.dirty_textures.add(tid)
        self._changed_textures.add(tid)

    # -- steps ---------------------------------------------------------------------------------
    def noisy_action(self, action: np.ndarray) -> np.ndarray:
        m = self.magnitudes.get("action_noise")
        if not m or self._rng is None:
            return action
        out = np.array(action, dtype=np.float64)
        out[:6] += self._rng.normal(0.0, ACTION_NOISE_STD * m, 6)
        return np.clip(out, -1.0, 1.0)

    def noisy_observation(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        m = self.magnitudes.get("obs_noise")
        if not m or self._rng is None:
            return obs
        out = dict(obs)
        for key, value in obs.items():
            if key.endswith("_image"):
                noise = self._rng.normal(0.0, PIXEL_NOISE_STD * m, value.shape)
                out[key] = np.clip(np.round(value + noise), 0, 255).astype(np.uint8)
        state = np.array(obs["state"], dtype=np.float32)
        state[EEF_POS] += self._rng.normal(0.0, EEF_NOISE_STD * m, 3).astype(np.float32)
        state[EEF_AXIS_ANGLE] += self._rng.normal(0.0, ORI_NOISE_STD * m, 3).astype(np.float32)
        out["state"] = state
        return out

    def push_target(self, step: int, config, grasped: set[int]) -> int | None:
        """The block to push before ``step`` (the top of a random stack, not held), or None."""
        d = self.draw
        if d is None or d.push_step is None or self._pushed or step != d.push_step or self._rng is None:
            return None
        tops = [stack[-1] for stack in config.stacks if stack and stack[-1] not in grasped]
        self._pushed = True
        if not tops:
            return None
        return int(tops[int(self._rng.integers(len(tops)))])

    def push_velocity(self) -> np.ndarray:
        """A horizontal velocity of ``PUSH_SPEED`` x magnitude in a random direction."""
        return self._horizontal_velocity(PUSH_SPEED * self.magnitudes.get("push", 0.0))

    def knock_target(self, step: int, grasped: set[int]) -> int | None:
        """The held block to knock out of the gripper before ``step``, or None: once per episode,
        at the first step from the drawn one on at which a block is held."""
        d = self.draw
        if d is None or d.knock_step is None or self._knock_until is not None or step < d.knock_step or not grasped:
            return None
        self._knock_until = step + KNOCK_OPEN_STEPS
        return min(grasped)

    def knock_velocity(self) -> np.ndarray:
        """A horizontal velocity of ``KNOCK_SPEED`` x magnitude in a random direction."""
        return self._horizontal_velocity(KNOCK_SPEED * self.magnitudes.get("knock", 0.0))

    def _horizontal_velocity(self, speed: float) -> np.ndarray:
        assert self._rng is not None
        angle = self._rng.uniform(0, 2 * np.pi)
        return np.array([np.cos(angle) * speed, np.sin(angle) * speed, 0.0])

    def knocked_action(self, step: int, action: np.ndarray) -> np.ndarray:
        """``action`` with the gripper forced open while a knock lasts."""
        if self._knock_until is None or step >= self._knock_until:
            return action
        out = np.array(action, dtype=np.float64)
        out[GRIPPER] = GRIPPER_OPEN
        return out
