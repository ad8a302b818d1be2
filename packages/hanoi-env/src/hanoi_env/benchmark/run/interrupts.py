"""Ctrl-C that lands between steps, never inside the simulator's or the writer's code.

Python delivers SIGINT as a ``KeyboardInterrupt`` at whatever bytecode runs next. Inside
a numba-compiled function (robosuite's controller maths) that surfaces as a
``SystemError``, and inside the results writer it can cut a row from its segment record.
While :func:`deferred_sigint` is active, the first SIGINT only sets a flag; the episode
loop and the session call :func:`raise_if_interrupted` at safe points (after each env
step, after each written row), which raises ``KeyboardInterrupt`` there. A second SIGINT
interrupts at once, as usual.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["deferred_sigint", "raise_if_interrupted"]

_pending = threading.Event()


def _handler(signum, frame) -> None:
    if _pending.is_set():  # second Ctrl-C: the user insists
        raise KeyboardInterrupt
    _pending.set()


def raise_if_interrupted() -> None:
    """Raise ``KeyboardInterrupt`` if a deferred SIGINT is pending (and clear it)."""
    if _pending.is_set():
        _pending.clear()
        raise KeyboardInterrupt


@contextmanager
def deferred_sigint() -> Iterator[None]:
    """Defer SIGINT to the next :func:`raise_if_interrupted` (main thread, default handler only)."""
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield  # SIGINT ignored (workers) or handled by someone else: leave it alone
        return
    _pending.clear()
    previous = signal.signal(signal.SIGINT, _handler)
    try:
        yield
        raise_if_interrupted()
    finally:
        signal.signal(signal.SIGINT, previous)
        _pending.clear()
