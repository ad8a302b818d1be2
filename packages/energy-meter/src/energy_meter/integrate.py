"""Pure numerics on sampled series: linear interpolation and trapezoidal integrals."""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Sequence


def segment(times: Sequence[float], t: float) -> int:
    """Index i with ``times[i] <= t < times[i + 1]`` (clamped to the first/last segment)."""
    if len(times) < 2:
        raise ValueError("need at least two samples")
    i = bisect_right(times, t) - 1
    return min(max(i, 0), len(times) - 2)


def interpolate(times: Sequence[float], values: Sequence[float], t: float) -> float:
    """Linear interpolation of ``values`` at ``t`` (``times`` ascending, t within their range)."""
    if len(times) == 1:
        return values[0]
    i = segment(times, t)
    t_a, t_b = times[i], times[i + 1]
    if t_b == t_a:
        return values[i + 1]
    return values[i] + (values[i + 1] - values[i]) * (t - t_a) / (t_b - t_a)


def partial_trapezoid(t_a: float, v_a: float, t_b: float, v_b: float, t: float) -> float:
    """Integral from ``t_a`` to ``t`` of the line through (t_a, v_a) and (t_b, v_b)."""
    if t_b == t_a:
        return 0.0
    v_t = v_a + (v_b - v_a) * (t - t_a) / (t_b - t_a)
    return (t - t_a) * (v_a + v_t) / 2.0


def trapezoid(times: Sequence[float], values: Sequence[float], t0: float, t1: float) -> float:
    """Integral over [t0, t1] of the piecewise-linear curve through the samples."""
    if t1 < t0:
        raise ValueError(f"t1 ({t1}) is before t0 ({t0})")
    if len(times) < 2 or t1 == t0:
        return values[0] * (t1 - t0) if len(times) == 1 else 0.0
    total = 0.0
    i = segment(times, t0)
    t = t0
    while t < t1:
        t_a, t_b = times[i], times[i + 1]
        end = min(t_b, t1) if i < len(times) - 2 else t1
        total += partial_trapezoid(t_a, values[i], t_b, values[i + 1], end) - partial_trapezoid(
            t_a, values[i], t_b, values[i + 1], t
        )
        t = end
        i += 1
    return total


def cumulative_trapezoid(times: Sequence[float], values: Sequence[float]) -> list[float]:
    """Running integral at each sample (0 at the first)."""
    out = [0.0] * len(times)
    for i in range(1, len(times)):
        out[i] = out[i - 1] + (values[i] + values[i - 1]) * (times[i] - times[i - 1]) / 2.0
    return out
