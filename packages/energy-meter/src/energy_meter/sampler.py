"""A background thread that reads every source at a fixed rate into :class:`Trace` objects."""

from __future__ import annotations

import itertools
import math
import statistics
import threading
import time
from collections.abc import Callable, Sequence

from energy_meter.errors import ConfigError, CounterDiscontinuity
from energy_meter.sources.base import Source
from energy_meter.trace import Trace

DEFAULT_RATE_HZ = 10.0
#: Longest time start() spends reading counters of unknown update period (NVML) quickly.
DEFAULT_PROBE_S = 0.5
PROBE_INTERVAL_S = 0.002
PROBE_CHANGES = 6
#: A source is dropped after this many failed reads in a row.
MAX_CONSECUTIVE_ERRORS = 3


#: The highest sampling rate accepted (samples per second).
MAX_RATE_HZ = 1000.0


def validate_rate(rate_hz: float) -> float:
    """``rate_hz`` as a float, or :class:`ConfigError` if it is not a positive finite number."""
    if isinstance(rate_hz, bool) or not isinstance(rate_hz, int | float):
        raise ConfigError(f"sampling rate must be a number of samples per second, got {rate_hz!r}")
    if not math.isfinite(rate_hz) or rate_hz <= 0:
        raise ConfigError(
            f"sampling rate must be a positive, finite number of samples per second "
            f"(e.g. 10), got {rate_hz!r}"
        )
    if rate_hz > MAX_RATE_HZ:
        raise ConfigError(
            f"sampling rate {rate_hz:g} Hz is above {MAX_RATE_HZ:g} Hz: each sample reads every source "
            f"(NVML, RAPL, /proc), so faster sampling measures the meter itself (1e9 Hz ran at about "
            f"11,600 samples/s on one core, 62 % busy) and never reaches the rate it records"
        )
    return float(rate_hz)


class Sampler:
    """Reads all sources every ``1 / rate_hz`` seconds, and on demand (window boundaries).

    The period is shortened where a counter could otherwise wrap twice between reads.
    Each reading is stamped with the monotonic clock at the middle of its read call.
    """

    def __init__(
        self,
        sources: Sequence[Source],
        rate_hz: float = DEFAULT_RATE_HZ,
        clock: Callable[[], float] = time.monotonic,
        probe_s: float = DEFAULT_PROBE_S,
    ) -> None:
        self.rate_hz = validate_rate(rate_hz)
        self.probe_s = probe_s
        self.sources = list(sources)
        self.clock = clock
        self.notes: list[str] = []
        self.period_s = 1.0 / self.rate_hz
        limits = [
            (s.info.max_poll_interval_s, s.info.device)
            for s in self.sources
            if s.info.max_poll_interval_s is not None
        ]
        if limits:
            limit, device = min(limits)
            if limit < self.period_s:
                self.notes.append(
                    f"sampling period shortened from {self.period_s:g} s to {limit:g} s so that "
                    f"the {device} counter is read at least twice per wrap"
                )
                self.period_s = limit
        self.traces = {s.info.id: Trace(s.info) for s in self.sources}
        self.lock = threading.Lock()
        self._failures = dict.fromkeys(self.traces, 0)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.ticks = 0

    @property
    def running(self) -> bool:
        """Whether the background thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    def sample(self) -> None:
        """Read every live source once, now (thread-safe)."""
        with self.lock:
            for source in self.sources:
                trace = self.traces[source.info.id]
                if trace.dropped is not None:
                    continue
                self._read_one(source, trace)

    def _read_one(self, source: Source, trace: Trace) -> None:
        before = self.clock()
        try:
            value = source.read()
        except CounterDiscontinuity as jump:
            t = (before + self.clock()) / 2.0
            trace.add_break(t, str(jump))
            trace.append(t, jump.value)
            self._failures[source.info.id] = 0
            return
        except Exception as err:  # a failing source must not stop the others
            t = (before + self.clock()) / 2.0
            message = f"{type(err).__name__}: {err}"
            trace.add_error(t, message)
            self._failures[source.info.id] += 1
            if self._failures[source.info.id] >= MAX_CONSECUTIVE_ERRORS:
                trace.drop(
                    t, f"{source.info.device} dropped after {MAX_CONSECUTIVE_ERRORS} failed "
                    f"reads in a row, the last: {message}"
                )
            return
        t = (before + self.clock()) / 2.0
        trace.append(t, float(value))
        self._failures[source.info.id] = 0

    def probe_update_periods(
        self, max_s: float, sleep: Callable[[float], None] = time.sleep
    ) -> dict[str, float]:
        """Read counters of unknown update period every 2 ms for up to ``max_s`` seconds.

        The median time between value changes becomes the trace's ``probed`` period, used
        to flag windows too short for the counter. Stops early if the clock does not move.
        Returns the periods found, by source id.
        """
        pending = {
            s.info.id: s for s in self.sources
            if self.traces[s.info.id].tracks_updates and s.info.update_period_s is None
            and self.traces[s.info.id].probed_period is None
        }
        changes: dict[str, list[float]] = {key: [] for key in pending}
        start = self.clock()
        while pending and self.clock() - start < max_s:
            before = self.clock()
            sleep(PROBE_INTERVAL_S)
            if self.clock() == before:
                break  # a frozen (test) clock: nothing can be learnt
            with self.lock:
                for key, source in list(pending.items()):
                    trace = self.traces[key]
                    n = len(trace)
                    self._read_one(source, trace)
                    if trace.dropped is not None:
                        del pending[key]
                    elif len(trace) > n and n and trace.values[-1] != trace.values[-2]:
                        changes[key].append(trace.times[-1])
                        if len(changes[key]) >= PROBE_CHANGES:
                            del pending[key]
        found = {}
        for key, times in changes.items():
            if len(times) >= 3:
                intervals = [b - a for a, b in itertools.pairwise(times)]
                self.traces[key].probed_period = statistics.median(intervals)
                found[key] = self.traces[key].probed_period
        return found

    def start(self) -> None:
        """Take a first reading, probe unknown counter update periods, start the thread."""
        if self._thread is not None:
            raise RuntimeError("sampler already started")
        self.sample()
        if self.probe_s > 0:
            self.probe_update_periods(self.probe_s)
        self._thread = threading.Thread(target=self._run, name="energy-meter-sampler", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        deadline = self.clock()
        while True:
            deadline += self.period_s
            delay = deadline - self.clock()
            if delay < 0:  # fell behind (suspended, overloaded): skip missed ticks
                deadline = self.clock()
                delay = 0.0
            if self._stop.wait(delay):
                return
            self.sample()
            self.ticks += 1

    def stop(self) -> None:
        """Stop the thread and take a last reading."""
        if self._thread is None:
            return
        self._stop.set()
        self._thread.join()
        self.sample()
