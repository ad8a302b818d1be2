"""The recorded readings of one source: monotonic times, values, breaks, read errors."""

from __future__ import annotations

import statistics
from array import array
from bisect import bisect_left, bisect_right
from collections import Counter, deque
from dataclasses import dataclass

from energy_meter.integrate import partial_trapezoid, segment
from energy_meter.provenance import Provenance
from energy_meter.sources.base import Quantity, Reading, SourceInfo

#: How many intervals between counter updates are kept to estimate the update period.
UPDATE_HISTORY = 256


@dataclass(frozen=True)
class Resolution:
    """How often a source's value really changes, and how that is known.

    ``how`` is ``probed`` (fast reads at start), ``observed`` (reads that found the counter
    standing still) or ``nominal`` (the source's documented period).
    """

    period_s: float
    how: str


class Trace:
    """Readings of one source, appended in time order (callers hold the sampler's lock).

    For a counter ``cumulative_at(t)`` interpolates the counter; for a gauge it is the
    running trapezoidal integral, kept per sample so any window costs O(log n).
    """

    def __init__(self, info: SourceInfo) -> None:
        self.info = info
        self.times = array("d")
        self.values = array("d")
        self._integral = array("d")  # gauges only
        self.breaks: list[tuple[float, str]] = []
        self.error_times = array("d")
        self.error_messages: Counter[str] = Counter()
        self.dropped: tuple[float, str] | None = None
        self.probed_period: float | None = None
        self._update_intervals: deque[float] = deque(maxlen=UPDATE_HISTORY)
        self._last_change: float | None = None
        self._stale_since_change = False
        self._tracks_updates = (
            info.reading is Reading.COUNTER
            and info.quantity is Quantity.ENERGY
            and info.provenance is Provenance.COUNTER
        )

    def __len__(self) -> int:
        return len(self.times)

    def append(self, t: float, value: float) -> None:
        """Record one reading at monotonic time ``t``."""
        if self.times:
            gap = t - self.times[-1]
            if self.info.wrap_period_s is not None and gap > self.info.wrap_period_s:
                self.breaks.append(
                    (t, f"no reading for {gap:.1f} s, longer than the counter's shortest wrap "
                        f"period ({self.info.wrap_period_s:.1f} s): wraps may have been missed")
                )
            if self._tracks_updates:
                self._track_update(t, value)
        if self.info.reading is Reading.GAUGE:
            if self.times:
                step = (value + self.values[-1]) * (t - self.times[-1]) / 2.0
                self._integral.append(self._integral[-1] + step)
            else:
                self._integral.append(0.0)
        self.times.append(t)
        self.values.append(value)

    def _track_update(self, t: float, value: float) -> None:
        if value != self.values[-1]:
            if self._last_change is not None and self._stale_since_change:
                self._update_intervals.append(t - self._last_change)
            self._last_change = t
            self._stale_since_change = False
        else:
            self._stale_since_change = True

    def add_break(self, t: float, reason: str) -> None:
        """Readings before ``t`` and from ``t`` on are not comparable."""
        self.breaks.append((t, reason))

    def add_error(self, t: float, message: str) -> None:
        """Record a failed read."""
        self.error_times.append(t)
        self.error_messages[message] += 1

    def drop(self, t: float, reason: str) -> None:
        """Stop using this source from ``t`` on."""
        self.dropped = (t, reason)

    def errors_between(self, t0: float, t1: float) -> int:
        """Number of failed reads in [t0, t1]."""
        return bisect_right(self.error_times, t1) - bisect_left(self.error_times, t0)

    def break_between(self, t0: float, t1: float) -> str | None:
        """Reason of the first break in (t0, t1], or None."""
        for t, reason in self.breaks:
            if t0 < t <= t1:
                return reason
        return None

    def last_break_before(self, t: float) -> float | None:
        """Time of the last break at or before ``t``."""
        times = [b for b, _ in self.breaks if b <= t]
        return max(times) if times else None

    def covers(self, t0: float, t1: float) -> bool:
        """Whether readings exist at or before ``t0`` and at or after ``t1``."""
        return bool(self.times) and self.times[0] <= t0 and self.times[-1] >= t1

    def cumulative_at(self, t: float) -> float:
        """Counter value (interpolated) or running integral of the gauge at ``t``."""
        times = self.times
        if len(times) == 1:
            return self.values[0] if self.info.reading is Reading.COUNTER else 0.0
        i = segment(times, t)
        if self.info.reading is Reading.COUNTER:
            t_a, t_b = times[i], times[i + 1]
            v_a, v_b = self.values[i], self.values[i + 1]
            return v_b if t_b == t_a else v_a + (v_b - v_a) * (t - t_a) / (t_b - t_a)
        return self._integral[i] + partial_trapezoid(
            times[i], self.values[i], times[i + 1], self.values[i + 1], t
        )

    def observed_update_period(self) -> float | None:
        """Median time between counter updates, when reads showed the counter standing still."""
        if len(self._update_intervals) < 3:
            return None
        return statistics.median(self._update_intervals)

    @property
    def tracks_updates(self) -> bool:
        """Whether this is a hardware energy counter whose update period is worth knowing."""
        return self._tracks_updates

    def resolution(self) -> Resolution | None:
        """The probed update period, else the observed one, else the nominal one, else None."""
        if self.probed_period is not None:
            return Resolution(self.probed_period, "probed")
        observed = self.observed_update_period()
        if observed is not None:
            return Resolution(observed, "observed")
        if self.info.update_period_s:
            return Resolution(self.info.update_period_s, "nominal")
        return None
