"""argparse value types shared by the ``hanoi-env`` and ``hanoi-bench`` command lines."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def int_at_least(minimum: int, maximum: int | None = None, why: str = "") -> Callable[[str], int]:
    """An argparse ``type`` accepting integers >= ``minimum`` (and <= ``maximum``, for the
    reason ``why``), with a one-line error."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {value}")
        if maximum is not None and value > maximum:
            raise argparse.ArgumentTypeError(f"expected an integer from {minimum} to {maximum:,}, got {value:,}"
                                             + (f" ({why})" if why else ""))
        return value

    parse.__name__ = f"int >= {minimum}"  # argparse names the type in its messages
    return parse


def float_at_least(minimum: float) -> Callable[[str], float]:
    """An argparse ``type`` accepting finite numbers >= ``minimum``, with a one-line error."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value) or value < minimum:
            raise argparse.ArgumentTypeError(f"expected a finite number >= {minimum:g}, got {text}")
        return value

    parse.__name__ = f"number >= {minimum:g}"
    return parse
