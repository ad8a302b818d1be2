"""Where the reach and grasp aim after grasps of a block that missed it.

A grasp whose fingers closed on less than the block missed a block perception puts where it
is not; retried at the same estimate it misses the same way. The n-th retry of a block aims
``offsets[n % len(offsets)]`` of its half size off the estimate along the agentview camera's
horizontal viewing direction, the direction one static camera resolves worst. Fingers that
close on the block after a shifted aim move its estimate (and those of the blocks beneath it)
by the shift; if that grasp then misses, the blocks beneath go back. Only a grasp that holds
ends the block's search.
"""

from __future__ import annotations

import numpy as np

from nsm_agent.agent.groups import GraspSearchConfig
from nsm_agent.agent.tracker import BlockTracker, Contact

__all__ = ["GraspSearch", "horizontal_viewing_direction"]


def horizontal_viewing_direction(projection: np.ndarray) -> np.ndarray:
    """Unit xy vector of a 3x4 camera matrix's optical axis (``P = K [R | t]``: its third row's
    first three entries, signed by ``det(P[:, :3])``, point from the camera into the scene)."""
    P = np.asarray(projection, dtype=np.float64)
    axis = np.sign(np.linalg.det(P[:, :3])) * P[2, :3]
    return axis[:2] / np.linalg.norm(axis[:2])


class GraspSearch:
    """Misses per block, the current aim shift, and the contact the last grasp made."""

    def __init__(self, config: GraspSearchConfig, viewing_direction: np.ndarray):
        self.config = config
        self.viewing_direction = viewing_direction
        self.misses: dict[int, int] = {}  # grasps of a block in a row that did not hold it
        self.shift = np.zeros(3)  # where the reach and grasp aim off the moved block's estimate
        self.contact: Contact | None = None  # the last grasp's aim shift and the supports it moved

    def aim(self, block: int, half_size: float) -> tuple[int, float]:
        """Set the aim for a new reach of ``block``; returns its misses so far and the offset (m)."""
        tries = self.misses.get(block, 0) if self.config.enabled else 0
        step = self.config.offsets[tries % len(self.config.offsets)] * half_size
        self.shift = np.r_[step * self.viewing_direction, 0.0]
        return tries, step

    def touched(self, contact: Contact) -> None:
        """The fingers closed on the block: its estimate took the shift, the aim is centred again."""
        self.contact, self.shift = contact, np.zeros(3)

    def held(self, block: int) -> None:
        """The grasp held ``block``: its search is over."""
        self.misses.pop(block, None)
        self.contact = None

    def failed(self, block: int, missed_grasp: bool, tracker: BlockTracker) -> None:
        """A sub-step failed; after a grasp that missed, the next aim moves on and a wrong aim's
        supports go back where they were seen."""
        if missed_grasp:
            self.misses[block] = self.misses.get(block, 0) + 1
            if self.contact is not None and self.contact.shift.any():
                tracker.undo_contact(self.contact)
        self.contact = None
        self.shift = np.zeros(3)
