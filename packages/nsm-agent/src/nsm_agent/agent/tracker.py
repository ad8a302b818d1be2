"""Block estimates from perception: median windows, occlusion, anchors and the held block.

A block at rest does not move, and single frames can be wrong where the gripper hides it
from one camera, so each block's position is the per-axis median of its last few
estimates. A block the agent does not hold keeps its estimate while the grip site is close
to it (the fingers hide it from both cameras and the estimates drift). A block in the
fingers follows the grip site, at the offset it had when the fingers closed on it: the
regression trees cannot extrapolate to a block lifted higher than any demonstration
lifted one. A block put down stays where it was let go of, and the blocks under one the
fingers close on stay where they were seen, until the cameras consistently see them
elsewhere (anchors). Stacks of blocks the agent never held sit as the environment
stacked them, centred on each other, and take their median xy.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from nsm_agent.agent.config import TrackingConfig
from nsm_agent.agent.failures import PerceptionError
from nsm_agent.world import align_stacks

__all__ = ["BlockTracker", "Contact", "Perception", "fingers_on"]


class Perception(Protocol):
    """What the tracker needs of :class:`~nsm_agent.perception.model.BlockPerception`."""

    def perceive(self, agentview: np.ndarray, wrist: np.ndarray, state: np.ndarray,
                 blocks: Iterable[Mapping[str, Any]]) -> Mapping[int, Any]: ...


@dataclass(frozen=True)
class Contact:
    """The fingers first closed on the moved block: the aim shift it was found at, and the
    blocks beneath it that the shift moved with it."""

    shift: np.ndarray
    supports: list[int]


def fingers_on(state: np.ndarray, half_size: float, config: TrackingConfig) -> bool:
    """Whether the fingers are closed on something a block of ``half_size`` wide (proprioception:
    the aperture ``state[6] - state[7]`` equals a held block's width within a millimetre)."""
    aperture, width = float(state[6] - state[7]), 2 * half_size
    return width - config.empty_grasp_margin_m <= aperture <= width + config.hold_margin_m


class BlockTracker:
    """Where the agent believes each block of the task is (see the module docstring)."""

    def __init__(self, config: TrackingConfig, perception: Perception, blocks: Mapping[int, Mapping[str, Any]]):
        self.config = config
        self.perception = perception
        self.blocks = dict(blocks)
        self.half = {b: float(spec["half_size"]) for b, spec in self.blocks.items()}
        self.positions: dict[int, np.ndarray] = {}
        self.estimates: dict[int, list[np.ndarray]] = {}
        self.anchors: dict[int, np.ndarray] = {}  # blocks put down, or under a lifted one: kept there
        self.grip_offset: np.ndarray | None = None  # held block centre minus grip site
        self._handled: set[int] = set()  # blocks the agent has had in its fingers
        self._doubts: dict[int, int] = {}  # frames in a row an anchored block was seen far off

    @property
    def holding(self) -> bool:
        """Whether a block is in the fingers (it follows the grip site)."""
        return self.grip_offset is not None

    def update(self, obs: Mapping[str, np.ndarray], *, moved: int | None, may_hold: bool, releasing: bool,
               aim_shift: np.ndarray, onto_top: Callable[[], np.ndarray]) -> Contact | None:
        """Fold one frame's perception into the estimates.

        ``moved`` is the block the running operator moves, ``may_hold`` whether it may be in
        the hand now, ``releasing`` whether the release sub-step runs, ``aim_shift`` where the
        grasp aimed off the moved block's estimate and ``onto_top`` the top of what it goes
        onto. Returns the :class:`Contact` on the frame the fingers first close on it.
        """
        seen = self.perception.perceive(obs["agentview_image"], obs["wrist_image"], obs["state"],
                                        self.blocks.values())
        eef = np.asarray(obs["state"][:3], dtype=np.float64)
        held, contact = None, None
        if may_hold and moved in self.positions and fingers_on(obs["state"], self.half[moved], self.config):
            held = moved
            if self.grip_offset is None:  # the estimate kept from before the hand came close
                contact = Contact(aim_shift, self.anchor_supports(held, aim_shift))
                self.positions[held] = self.positions[held] + aim_shift
                self.grip_offset = self.positions[held] - eef
            self.positions[held] = eef + self.grip_offset
            self.estimates[held] = [self.positions[held]]
            self.anchors.pop(held, None)
            self._handled.add(held)
        else:
            if self.grip_offset is not None and releasing:  # let go of here: it rests on its support
                rest = np.r_[self.positions[moved][:2], onto_top()[2] + self.half[moved]]
                if self.config.placed_anchors:
                    self.anchors[moved] = rest
                    self._doubts[moved] = 0
                self.positions[moved] = rest.copy()
            self.grip_offset = None
        for b, p in seen.items():
            if b != held:
                self._fold(b, p, eef)
        if self.config.align_stacks:
            untouched = [b for b in self.positions if b not in self._handled]
            self.positions = align_stacks(self.positions, self.half, untouched)
        return contact

    def _fold(self, b: int, p: Any, eef: np.ndarray) -> None:
        """One block's new estimate, unless the hand hides it or an anchor keeps it."""
        near = b in self.positions and np.linalg.norm(self.positions[b] - eef) < self.config.occlusion_radius_m
        if not p.found or near:
            return
        window = self.estimates.setdefault(b, [])
        window.append(np.asarray(p.position, dtype=np.float64))
        del window[:-self.config.median_window]
        estimate = np.median(np.array(window), axis=0)
        if b in self.anchors:
            far = np.linalg.norm(estimate - self.anchors[b]) >= self.config.placed_trust_m
            self._doubts[b] = self._doubts[b] + 1 if far else 0
            if self._doubts[b] < self.config.placed_doubt_frames:
                return
            del self.anchors[b]
        self.positions[b] = estimate

    def require_all(self) -> None:
        """Raise :class:`PerceptionError` naming each block of the task no camera has shown."""
        lost = [b for b in self.blocks if b not in self.positions]
        if lost:
            names = ", ".join(f"block {b} ({self.blocks[b]['colour']})" for b in lost)
            raise PerceptionError(f"perception cannot find {names} in either camera")

    def anchor_supports(self, lifted: int, shift: np.ndarray) -> list[int]:
        """Keep the blocks under ``lifted`` where they are now, moved by ``shift``; returns them."""
        if not self.config.support_anchors:
            return []
        top = self.positions[lifted]
        supports = [b for b, p in self.positions.items() if b != lifted and p[2] < top[2]
                    and np.linalg.norm(p[:2] - top[:2]) < self.config.support_radius_m]
        for b in supports:
            self.anchors[b] = self.positions[b] + shift
            self.positions[b] = self.anchors[b].copy()
            self._doubts[b] = 0
        return supports

    def undo_contact(self, contact: Contact) -> None:
        """A grasp that missed after a shifted aim: its supports go back where they were seen."""
        for b in contact.supports:
            if b in self.anchors:
                self.anchors[b] = self.anchors[b] - contact.shift
                self.positions[b] = self.anchors[b].copy()

    def doubt(self, block: int) -> None:
        """Stop keeping ``block`` where it was put: the next estimates say where it is."""
        self.anchors.pop(block, None)

    def forget(self) -> None:
        """Drop every estimate window and anchor (re-perception starts afresh)."""
        self.estimates.clear()
        self.anchors.clear()

    def fresh(self, block: int) -> bool:
        """Whether ``block``'s median window is full of estimates."""
        return len(self.estimates.get(block, ())) >= self.config.median_window

    def windows_full(self) -> bool:
        """Whether every block not kept where it was put has a full median window."""
        return all(b in self.anchors or self.fresh(b) for b in self.blocks)
