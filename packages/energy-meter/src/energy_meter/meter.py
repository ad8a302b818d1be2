"""EnergyMeter: the one object users hold. Start it, open windows, read results."""

from __future__ import annotations

import functools
import itertools
import math
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType, TracebackType
from typing import Any, ParamSpec, TypeVar

from energy_meter.cuda_sync import resolve_synchroniser
from energy_meter.errors import BusyBaselineError, ConfigError, WindowError
from energy_meter.idle import BUSY_CPU_PCT, IdleBaseline, this_host
from energy_meter.result import WindowResult
from energy_meter.sampler import DEFAULT_PROBE_S, DEFAULT_RATE_HZ, Sampler, validate_rate
from energy_meter.sources import Discovery, Source, discover
from energy_meter.sources.base import Quantity
from energy_meter.sources.rapl import DEFAULT_ROOT
from energy_meter.windows import OpenWindow, WindowRegistry, summarise_window

P = ParamSpec("P")
R = TypeVar("R")
_TOTAL_KEY = "\x00total"  # the implicit whole-run window; no user name can collide with it


class WindowHandle:
    """What ``with meter.window(name) as w`` yields; ``w.result`` is set when the block ends."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.result: WindowResult | None = None


class EnergyMeter:
    """Measures energy of every source found here over named, possibly overlapping windows.

    >>> with EnergyMeter() as meter:           # doctest: +SKIP
    ...     meter.begin("episode-1"); run(); res = meter.end("episode-1")
    >>> meter.result.total.energy_j.value      # doctest: +SKIP

    ``rate_hz``: sampling rate; ``probe_s``: at most this long, ``start()`` reads counters
    of unknown update period (NVML) quickly to learn it; ``gpus``: ``"auto"``, ``"none"``
    or CUDA indices; ``cpu``: ``"auto"``, ``"rapl"``, ``"estimate"`` or ``"none"``;
    ``tdp_w``/``cpu_idle_w``/``cpu_curve`` (``"linear"`` or CodeCarbon's ``"cubic"``)
    tune the CPU estimate; ``tracking``: ``"machine"`` (every process counts) or
    ``"process"`` (the CPU estimate is this process tree's share, and its CPU time is
    ``utilization["cpu:process"]``); ``idle``: a saved baseline, matched to the devices
    measured here by GPU UUID, name and host (:class:`~energy_meter.errors.BaselineMismatchError`
    if it is from another device); ``sync_cuda``: synchronise CUDA at window boundaries
    (None: whenever PyTorch has initialised CUDA, see :mod:`energy_meter.cuda_sync`);
    ``sources`` adds custom :class:`~energy_meter.sources.Source` objects (with
    ``discover_devices=False``, only those are used); ``rapl_root``, ``nvml`` and
    ``clock`` replace the sysfs root, the pynvml module and the monotonic clock.

    Figures are whole-device: windows that overlap in time each include everything the
    device drew meanwhile, so their energies are not additive (each result says which
    windows it overlapped). With ``tracking="process"`` the CPU estimate is this process
    tree's share; RAPL and NVML have no per-process energy.
    """

    def __init__(
        self,
        *,
        rate_hz: float = DEFAULT_RATE_HZ,
        probe_s: float = DEFAULT_PROBE_S,
        gpus: str | Sequence[int] = "auto",
        cpu: str = "auto",
        tdp_w: float | None = None,
        cpu_idle_w: float | None = None,
        idle: IdleBaseline | None = None,
        sources: Sequence[Source] = (),
        discover_devices: bool = True,
        rapl_root: Path | str = DEFAULT_ROOT,
        nvml: ModuleType | None = None,
        clock: Callable[[], float] = time.monotonic,
        tracking: str = "machine",
        cpu_curve: str = "linear",
        sync_cuda: bool | None = None,
        cuda_modules: Mapping[str, ModuleType] | None = None,
    ) -> None:
        rate_hz = validate_rate(rate_hz)
        if isinstance(probe_s, bool) or not isinstance(probe_s, int | float) or not (
            math.isfinite(probe_s) and probe_s >= 0
        ):
            raise ConfigError(f"probe_s must be a number of seconds >= 0, got {probe_s!r}")
        self.clock = clock
        if discover_devices:
            self.discovery = discover(
                gpus, cpu, tdp_w=tdp_w, cpu_idle_w=cpu_idle_w, rapl_root=rapl_root,
                nvml=nvml, clock=clock, tracking=tracking, cpu_curve=cpu_curve,
            )
        else:
            self.discovery = Discovery()
        self.discovery.sources.extend(sources)
        ids = [s.info.id for s in self.discovery.sources]
        duplicates = sorted({i for i in ids if ids.count(i) > 1})
        if duplicates:
            raise ConfigError(f"two sources have the same id: {', '.join(duplicates)}")
        self.sampler = Sampler(self.discovery.sources, rate_hz, clock, probe_s)
        gpu_indices = sorted({
            int(s.info.device.split(":")[1]) for s in self.discovery.sources
            if s.info.kind == "gpu" and s.info.device.split(":")[1].isdigit()
        })
        try:
            self._sync, sync_note = resolve_synchroniser(sync_cuda, gpu_indices, cuda_modules)
        except ConfigError:
            self.discovery.close()
            raise
        if gpu_indices:
            self.discovery.notes.append(sync_note)
        self.host = this_host()
        self._idle: IdleBaseline | None = None
        try:
            self.idle = idle
        except ConfigError:  # a baseline from another host or device: release the devices
            self.discovery.close()
            raise
        self.results: list[WindowResult] = []
        self.result: WindowResult | None = None
        self._windows = WindowRegistry()
        self._lock = threading.Lock()
        self._origin: float | None = None
        self._stopped = False
        self._keys = itertools.count()

    @property
    def idle(self) -> IdleBaseline | None:
        """The idle baseline in use, keyed by this meter's device ids (None: no baseline)."""
        return self._idle

    @idle.setter
    def idle(self, baseline: IdleBaseline | None) -> None:
        infos = [s.info for s in self.discovery.sources]
        self._idle = None if baseline is None else baseline.matched_to(infos, self.host)

    # lifecycle ---------------------------------------------------------------------------
    @property
    def running(self) -> bool:
        """Whether the meter has been started and not stopped."""
        return self._origin is not None and not self._stopped

    def start(self) -> EnergyMeter:
        """Start sampling and the implicit whole-run window. A meter starts once."""
        if self._origin is not None:
            raise WindowError("meter already started (a meter is started once)")
        self.sampler.start()
        with self._lock:
            self._origin = self.clock()
            self._windows.begin(_TOTAL_KEY, self._origin, name="total", user=False)
        return self

    def stop(self) -> WindowResult:
        """End every open window, stop sampling, release devices; returns the whole-run result."""
        self._require_running()
        t1 = self._boundary()
        with self._lock:
            for key in self._windows.names:
                if key != _TOTAL_KEY:
                    self.results.append(self._close(key, t1))
            self.result = self._close(_TOTAL_KEY, t1)
        self._stopped = True
        self.sampler.stop()
        self.discovery.close()
        return self.result

    def __enter__(self) -> EnergyMeter:
        return self.start()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self.running:
            self.stop()

    def _require_running(self) -> None:
        if self._origin is None:
            raise WindowError("the meter is not running: call start() or use `with EnergyMeter() as m`")
        if self._stopped:
            raise WindowError("the meter has been stopped; create a new EnergyMeter to measure again")

    def _boundary(self) -> float:
        """A window boundary: finish queued CUDA work, the time now, a fresh reading of every source."""
        if self._sync is not None:
            self._sync()
        t = self.clock()
        self.sampler.sample()
        return t

    def _close(self, key: str, t1: float) -> WindowResult:
        window = self._windows.end(key)
        return self._summarise(window, t1)

    def _summarise(self, window: OpenWindow, t1: float) -> WindowResult:
        assert self._origin is not None
        notes = self.discovery.notes + self.sampler.notes
        if self._idle is not None:
            notes = notes + list(self._idle.notes)
        if window.overlaps:
            names = ", ".join(repr(n) for n in sorted(window.overlaps))
            notes = [*notes, (
                f"overlapped window(s) {names}: figures are whole-device, so overlapping "
                "windows each include the same energy and are not additive"
            )]
        with self.sampler.lock:
            return summarise_window(
                window, t1, origin=self._origin, traces=self.sampler.traces,
                unavailable=self.discovery.unavailable, idle=self._idle,
                rate_hz=self.sampler.rate_hz, period_s=self.sampler.period_s,
                notes=notes,
            )

    # windows -----------------------------------------------------------------------------
    def begin(self, name: str) -> None:
        """Open the window ``name`` now. Windows may overlap; names must be unique while open."""
        self._check_name(name)
        self._begin(name, name)

    def _begin(self, key: str, name: str) -> None:
        self._require_running()
        t0 = self._boundary()
        with self._lock:
            self._windows.begin(key, t0, name, user=not key.startswith("\x00idle"))

    def end(self, name: str) -> WindowResult:
        """Close the window ``name`` and return its result (also appended to ``results``)."""
        self._check_name(name)
        return self._end(name)

    def _end(self, key: str) -> WindowResult:
        self._require_running()
        with self._lock:
            if key not in self._windows:
                open_names = ", ".join(repr(n) for n in self._open_names()) or "none"
                raise WindowError(
                    f"cannot end window {key!r}: it was never begun or has already ended "
                    f"(open windows: {open_names})"
                )
        t1 = self._boundary()
        with self._lock:
            result = self._close(key, t1)
            self.results.append(result)
        return result

    def snapshot(self) -> WindowResult:
        """The whole-run result so far, without ending anything."""
        self._require_running()
        t1 = self._boundary()
        with self._lock:
            return self._summarise(self._windows.get(_TOTAL_KEY), t1)

    @staticmethod
    def _check_name(name: str) -> None:
        if not isinstance(name, str) or not name or name.startswith("\x00"):
            raise WindowError(f"a window name must be a non-empty string, got {name!r}")

    @property
    def open_windows(self) -> list[str]:
        """Names of the windows begun and not yet ended (user windows only)."""
        with self._lock:
            return self._open_names()

    def _open_names(self) -> list[str]:
        return [
            self._windows.get(k).name for k in self._windows.names
            if k != _TOTAL_KEY and not k.startswith("\x00idle")
        ]

    @contextmanager
    def window(self, name: str) -> Iterator[WindowHandle]:
        """``with meter.window("train") as w: ...`` then ``w.result``; ends even on error."""
        self._check_name(name)
        handle = WindowHandle(name)
        self._begin(name, name)
        try:
            yield handle
        finally:
            handle.result = self._end(name)

    def measure(self, name: str | None = None) -> Callable[[Callable[P, R]], Callable[P, R]]:
        """Decorator: each call of the function is a window (default name: its qualified name).

        Calls may overlap (threads, recursion); each result is appended to ``results``.
        """

        def decorate(fn: Callable[P, R]) -> Callable[P, R]:
            label = name or fn.__qualname__

            @functools.wraps(fn)
            def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
                key = f"\x00call:{label}#{next(self._keys)}"
                self._begin(key, label)
                try:
                    return fn(*args, **kwargs)
                finally:
                    self._end(key)

            return wrapper

        return decorate

    # idle --------------------------------------------------------------------------------
    def measure_idle(
        self,
        seconds: float = 10.0,
        *,
        max_cpu_util_pct: float = BUSY_CPU_PCT,
        refuse_busy: bool = False,
    ) -> IdleBaseline:
        """Sleep ``seconds`` and keep the mean power per device as the idle baseline.

        Run nothing else meanwhile. Windows ended afterwards report idle and net energy.
        The baseline records the CPU utilisation seen meanwhile; above ``max_cpu_util_pct``
        (other work on the machine) it is flagged, and every window using it says so, or,
        with ``refuse_busy=True``, :class:`~energy_meter.errors.BusyBaselineError` is raised
        (its ``baseline`` attribute holds the measurement) and the baseline is not used.
        """
        if isinstance(seconds, bool) or not isinstance(seconds, int | float) or not (
            math.isfinite(seconds) and seconds > 0
        ):
            raise ConfigError(f"idle measurement needs a positive number of seconds, got {seconds!r}")
        if isinstance(max_cpu_util_pct, bool) or not isinstance(max_cpu_util_pct, int | float) or not (
            0 <= max_cpu_util_pct <= 100
        ):
            raise ConfigError(f"max_cpu_util_pct must be a percentage in [0, 100], got {max_cpu_util_pct!r}")
        key = f"\x00idle#{next(self._keys)}"
        self._begin(key, "idle")
        time.sleep(seconds)
        t1 = self._boundary()
        with self._lock:
            result = self._close(key, t1)
        baseline = IdleBaseline.from_window(
            result, [src.info for src in self.discovery.sources], self.host, max_cpu_util_pct
        )
        busy = baseline.busy_reason(max_cpu_util_pct)
        if busy is not None and refuse_busy:
            raise BusyBaselineError(
                f"{busy}. Measure it again on a quiet machine, or accept it (--allow-busy, "
                "refuse_busy=False)", baseline,
            )
        self._idle = baseline
        return baseline

    # description -------------------------------------------------------------------------
    def devices(self) -> dict[str, Any]:
        """What is measured here, how, and what is not (with reasons and fixes)."""
        return {
            "sources": [s.info.to_dict() for s in self.discovery.sources],
            "unavailable": [u.to_dict() for u in self.discovery.unavailable],
            "notes": self.discovery.notes + self.sampler.notes,
        }

    def live(self) -> list[dict[str, Any]]:
        """Latest power and energy since start of each energy source, for live monitoring.

        One entry per device: ``device``, ``kind``, ``provenance``, ``power_w`` (from the
        last two readings: counter difference over their interval, or the last gauge
        reading) and ``energy_j`` (since the first reading). Sources dropped after errors
        or with fewer than two readings are left out.
        """
        out = []
        with self.sampler.lock:
            for trace in self.sampler.traces.values():
                info = trace.info
                if info.quantity is not Quantity.ENERGY or len(trace) < 2 or trace.dropped:
                    continue
                (t_a, t_b), (v_a, v_b) = trace.times[-2:], trace.values[-2:]
                rate = (v_b - v_a) / (t_b - t_a) if t_b > t_a else 0.0
                power = v_b if info.unit == "W" else rate  # a power gauge reads watts
                energy = trace.cumulative_at(t_b) - trace.cumulative_at(trace.times[0])
                out.append({
                    "device": info.device, "kind": info.kind, "provenance": info.provenance.value,
                    "power_w": power, "energy_j": energy,
                })
        return out

    def power_trace(self, max_points: int = 2000) -> dict[str, dict[str, list[float]]]:
        """Power of each energy source over time, binned to at most ``max_points`` points.

        Keys are device ids; ``t`` is seconds since start (bin centres), ``power_w`` the mean
        power in each bin (counter differences, or gauge integrals, over the bin).
        """
        if self._origin is None:
            return {}
        out: dict[str, dict[str, list[float]]] = {}
        with self.sampler.lock:
            for trace in self.sampler.traces.values():
                if trace.info.quantity is not Quantity.ENERGY or len(trace) < 2:
                    continue
                t_first, t_last = trace.times[0], trace.times[-1]
                if trace.dropped is not None:
                    t_last = min(t_last, trace.dropped[0])
                n_bins = max(1, min(max_points, len(trace) - 1))
                width = (t_last - t_first) / n_bins
                if width <= 0:
                    continue
                times, powers = [], []
                edge = t_first
                cum_edge = trace.cumulative_at(edge)
                for k in range(1, n_bins + 1):
                    nxt = t_first + k * width
                    cum_next = trace.cumulative_at(nxt)
                    times.append(round((edge + nxt) / 2.0 - self._origin, 6))
                    powers.append((cum_next - cum_edge) / width)
                    edge, cum_edge = nxt, cum_next
                out[trace.info.device] = {"t": times, "power_w": powers}
        return out
