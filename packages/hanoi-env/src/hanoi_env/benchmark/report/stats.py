"""Point estimates with 95 % confidence intervals.

Rates (success, plan optimality) use the Wilson score interval, which stays inside
[0, 1] and is sound for 0 or N successes out of N; means (advancement, duration, energy,
power) use Student's t interval (clipped to ``lower``/``upper`` when given).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["Z95", "Estimate", "mean_ci", "rate_ci", "wilson"]

Z95 = 1.959963984540054


@dataclass(frozen=True)
class Estimate:
    """``value`` with its 95 % interval ``[low, high]`` (None when n < 2 for means) over ``n``."""

    value: float | None
    low: float | None
    high: float | None
    n: int

    def scaled(self, factor: float) -> Estimate:
        def f(v: float | None) -> float | None:
            return None if v is None else v * factor

        return Estimate(f(self.value), f(self.low), f(self.high), self.n)


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion."""
    if n <= 0:
        raise ValueError("a Wilson interval needs n >= 1")
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in 0..{n}, got {successes}")
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)  # exact ends (no rounding residue)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


def rate_ci(successes: int, n: int) -> Estimate:
    """A proportion with its Wilson interval (value None for n = 0)."""
    if n == 0:
        return Estimate(None, None, None, 0)
    lo, hi = wilson(successes, n)
    return Estimate(successes / n, lo, hi, n)


def mean_ci(values: Sequence[float], lower: float | None = None, upper: float | None = None) -> Estimate:
    """Sample mean with Student's t 95 % interval."""
    n = len(values)
    if n == 0:
        return Estimate(None, None, None, 0)
    m = math.fsum(values) / n
    if n == 1:
        return Estimate(m, None, None, 1)
    from scipy.stats import t

    sd = math.sqrt(math.fsum((v - m) ** 2 for v in values) / (n - 1))
    half = float(t.ppf(0.975, n - 1)) * sd / math.sqrt(n)
    lo, hi = m - half, m + half
    if lower is not None:
        lo = max(lo, lower)
    if upper is not None:
        hi = min(hi, upper)
    return Estimate(m, lo, hi, n)
