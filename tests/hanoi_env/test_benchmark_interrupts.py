"""Deferred Ctrl-C: a SIGINT during a serial run lands at the next safe point, not mid-step."""

import os
import signal

import pytest

from hanoi_env.benchmark.run.interrupts import deferred_sigint, raise_if_interrupted


@pytest.fixture(autouse=True)
def default_sigint():
    """Python's own SIGINT handler, whatever the test process inherited (a shell starts
    background jobs with SIGINT ignored, where deferring has nothing to do)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def test_first_sigint_is_deferred_to_the_next_safe_point():
    reached = []
    with pytest.raises(KeyboardInterrupt), deferred_sigint():
        os.kill(os.getpid(), signal.SIGINT)
        reached.append("after the signal")  # would not run if the signal raised here
        raise_if_interrupted()
        reached.append("after the safe point")
    assert reached == ["after the signal"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_second_sigint_interrupts_at_once():
    with pytest.raises(KeyboardInterrupt), deferred_sigint():
        os.kill(os.getpid(), signal.SIGINT)
        os.kill(os.getpid(), signal.SIGINT)
        pytest.fail("the second SIGINT should have raised")


def test_a_pending_interrupt_at_the_end_of_the_block_is_raised():
    with pytest.raises(KeyboardInterrupt), deferred_sigint():
        os.kill(os.getpid(), signal.SIGINT)
    raise_if_interrupted()  # nothing left pending afterwards


def test_no_effect_where_sigint_is_ignored():
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with deferred_sigint():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)
