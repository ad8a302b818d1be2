"""The agent's modes and what moves it between them.

``ACT`` runs the plan's skills. A failed sub-step (:class:`~nsm_agent.agent.failures.Failure`)
goes to ``BACK_OFF``: open and rise straight up to the demonstrations' start heights (a fixed
motion, not a skill: after a failure the arm can be anywhere, where no demonstration starts),
hold until every estimate is fresh, then replan. A mid-episode replan that finds no plan goes
to ``REPERCEIVE``: hold still while fresh estimates fill the median windows (a block just
knocked is still moving) and plan again. ``DONE`` holds still to the end. :func:`next_mode` is
the one transition function; :class:`Recovery` keeps the mode and its counters.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from nsm_agent.agent.config import RecoveryConfig
from nsm_agent.agent.failures import AgentFailure, Failure

__all__ = ["HOLD", "Event", "Mode", "Recovery", "next_mode"]

HOLD = np.array([0, 0, 0, 0, 0, 0, -1], dtype=np.float32)  # no motion, gripper open


class Mode(enum.Enum):
    ACT = "act"
    BACK_OFF = "back-off"
    REPERCEIVE = "reperceive"
    DONE = "done"


class Event(enum.Enum):
    FAILED = "failed"  # a sub-step failed
    RISEN = "risen"  # the back-off is over: replan
    NO_PLAN = "no-plan"  # a replan found no plan from what is seen
    LOOKED = "looked"  # the re-perception hold is over: plan again
    FINISHED = "finished"  # the plan is done


_TRANSITIONS = {
    (Mode.ACT, Event.FAILED): Mode.BACK_OFF,
    (Mode.ACT, Event.NO_PLAN): Mode.REPERCEIVE,
    (Mode.ACT, Event.FINISHED): Mode.DONE,
    (Mode.BACK_OFF, Event.RISEN): Mode.ACT,
    (Mode.REPERCEIVE, Event.LOOKED): Mode.ACT,
}


def next_mode(mode: Mode, event: Event) -> Mode:
    """The mode after ``event`` in ``mode``; an event a mode does not expect is a bug (ValueError)."""
    try:
        return _TRANSITIONS[mode, event]
    except KeyError:
        raise ValueError(f"no transition from mode {mode.value!r} on {event.value!r}") from None


@dataclass
class Recovery:
    """The agent's mode, the failure being recovered, and the episode's recovery count."""

    config: RecoveryConfig
    mode: Mode = Mode.ACT
    recoveries: int = 0
    steps: int = 0  # steps spent in the current BACK_OFF or REPERCEIVE
    reason: str = ""  # BACK_OFF: the failure's reason; REPERCEIVE: the replan's
    tries: int = 0  # REPERCEIVE: how many times a plan was looked for again

    def _to(self, event: Event) -> None:
        self.mode = next_mode(self.mode, event)
        self.steps = 0

    def count(self, why: str) -> None:
        """One more recovery; past ``max_recoveries`` the episode ends (:class:`AgentFailure`)."""
        self.recoveries += 1
        if self.recoveries > self.config.max_recoveries:
            raise AgentFailure(f"gave up after {self.config.max_recoveries} recoveries; last: {why}")

    def fail(self, failure: Failure) -> None:
        """A failed sub-step: count it and back off."""
        self.count(failure.reason)
        self._to(Event.FAILED)
        self.reason = failure.reason

    def finish(self) -> None:
        self._to(Event.FINISHED)

    def look_again(self, reason: str, tries: int) -> None:
        """No plan from what is seen: hold still and look again (``tries`` so far, this one included)."""
        self._to(Event.NO_PLAN)
        self.reason, self.tries = reason, tries

    def may_look_again(self, tries: int) -> bool:
        return tries < self.config.reperceive_tries

    def back_off(self, table_z: float, grip_z: float, windows_full: bool) -> np.ndarray | None:
        """The back-off's next action, or None when it is over (the mode is ``ACT`` again, and
        :attr:`reason` says why the agent backed off): risen to the height, or after
        ``back_off_steps``, and every estimate fresh or ``reperceive_steps`` more have passed."""
        c = self.config
        self.steps += 1
        dz = table_z + c.back_off_height_m - grip_z
        risen = dz <= c.back_off_tolerance_m or self.steps > c.back_off_steps
        if risen and (windows_full or self.steps > c.back_off_steps + c.reperceive_steps):
            self._to(Event.RISEN)
            return None
        action = HOLD.copy()
        if not risen:
            action[2] = np.clip(c.back_off_gain * dz, 0.0, c.back_off_max_speed)
        return action

    def hold_to_look(self) -> bool:
        """One step of the re-perception hold: True while it holds, False when it is over (the mode
        is ``ACT`` again; :attr:`reason` and :attr:`tries` say what to plan again)."""
        self.steps += 1
        if self.steps <= self.config.reperceive_steps:
            return True
        self._to(Event.LOOKED)
        return False
