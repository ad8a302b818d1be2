"""CPU utilisation from psutil's cumulative CPU times: system-wide, and of one process tree.

The busy time of the CPUs this process may run on is a counter (seconds), so a window's
utilisation is exact up to the kernel's clock tick: busy seconds gained / (CPUs x duration).
The process-tree variant counts the user + system CPU time of a process and all its
descendants (CodeCarbon's ``tracking_mode="process"``), so other users' work is left out.
GPU utilisation comes from NVML (:class:`energy_meter.sources.nvml.NvmlUtilization`).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

import psutil

from energy_meter.provenance import Provenance
from energy_meter.sources.base import Quantity, Reading, Source, SourceInfo


def usable_cpus() -> list[int]:
    """Indices of the logical CPUs this process may run on."""
    try:
        return sorted(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return list(range(psutil.cpu_count() or 1))


def clock_tick_s() -> float:
    """Resolution of the kernel's CPU time accounting (1 / USER_HZ)."""
    try:
        return 1.0 / os.sysconf("SC_CLK_TCK")
    except (AttributeError, ValueError, OSError):
        return 0.01


def busy_and_total(cpus: list[int]) -> tuple[float, float]:
    """Summed busy and total CPU seconds of ``cpus`` (psutil's definition of busy)."""
    per_cpu = psutil.cpu_times(percpu=True)
    busy = total = 0.0
    for index in cpus:
        if index >= len(per_cpu):
            continue
        times = per_cpu[index]
        all_time = sum(times)
        # guest time is already counted in user/nice on Linux
        all_time -= getattr(times, "guest", 0.0) + getattr(times, "guest_nice", 0.0)
        idle = times.idle + getattr(times, "iowait", 0.0)
        busy += all_time - idle
        total += all_time
    return busy, total


class CpuUtilization(Source):
    """Busy seconds per usable CPU, a counter: window utilisation = 100 x gain / duration."""

    def __init__(self, cpus: list[int] | None = None) -> None:
        self.cpus = usable_cpus() if cpus is None else list(cpus)
        self.info = SourceInfo(
            device="cpu:all",
            kind="cpu",
            quantity=Quantity.UTILIZATION,
            reading=Reading.COUNTER,
            provenance=Provenance.COUNTER,
            name=f"CPU utilisation ({len(self.cpus)} logical CPUs)",
            method="psutil.cpu_times(percpu=True): busy = total - idle - iowait",
            unit="s",
            update_period_s=clock_tick_s(),
        )

    def read(self) -> float:
        busy, _total = busy_and_total(self.cpus)
        return busy / max(len(self.cpus), 1)


class ProcessTreeTimes:
    """Cumulative CPU seconds of process ``pid`` and its descendants, since the first call.

    Each process counts its user + system time plus that of its children it has waited
    for (``children_user`` + ``children_system``: the kernel adds a child's whole CPU time
    to its parent when the parent reaps it). A process seen for the first time counts from
    zero; one that is gone gives back the time it had when last seen, since its parent
    now holds it. So a descendant that starts and ends between two looks at the tree is
    still counted, when its parent reaps it. Finding the descendants reads every process's
    /proc entry, so it is done at most every ``refresh_s`` seconds; known processes are
    read at every call. Calls within ``reuse_s`` of the previous one (two sources reading
    in one sampler tick) return its value. The result never decreases; time of an orphan
    that some other process reaps is lost. Processes are told apart by (pid, start time).
    """

    def __init__(
        self,
        pid: int | None = None,
        refresh_s: float = 1.0,
        reuse_s: float = 0.005,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.pid = os.getpid() if pid is None else pid
        self.root = psutil.Process(self.pid)
        self.refresh_s = refresh_s
        self.reuse_s = reuse_s
        self._clock = clock
        self._procs: list[psutil.Process] = [self.root]
        self._refreshed: float | None = None
        self._read_at: float | None = None
        self._last: dict[tuple[int, float], float] | None = None
        self._signed = 0.0  # may dip while a child is gone but not yet reaped
        self._total = 0.0

    def _tree(self, now: float) -> list[psutil.Process]:
        if self._refreshed is None or now - self._refreshed >= self.refresh_s:
            self._refreshed = now
            try:
                self._procs = [self.root, *self.root.children(recursive=True)]
            except psutil.Error:
                self._procs = [self.root]
        return self._procs

    def __call__(self) -> float:
        now = self._clock()
        if self._read_at is not None and now - self._read_at < self.reuse_s:
            return self._total
        self._read_at = now
        current: dict[tuple[int, float], float] = {}
        alive = []
        for proc in self._tree(now):
            try:
                with proc.oneshot():
                    t = proc.cpu_times()
                    key = (proc.pid, proc.create_time())
            except psutil.Error:
                continue  # exited (its parent holds its time once it is reaped), or not ours
            current[key] = t.user + t.system + t.children_user + t.children_system
            alive.append(proc)
        self._procs = alive or [self.root]
        if self._last is not None:
            gained = sum(v - self._last.get(k, 0.0) for k, v in current.items())
            gone = sum(v for k, v in self._last.items() if k not in current)
            self._signed += gained - gone
            self._total = max(self._total, self._signed)
        self._last = current
        return self._total


class ProcessUtilization(Source):
    """CPU seconds per usable CPU used by one process tree, a counter (``cpu:process``)."""

    def __init__(self, tree: Callable[[], float], cpus: list[int] | None = None) -> None:
        self.cpus = usable_cpus() if cpus is None else list(cpus)
        self._tree = tree
        pid = getattr(tree, "pid", None)
        self.info = SourceInfo(
            device="cpu:process",
            kind="cpu",
            quantity=Quantity.UTILIZATION,
            reading=Reading.COUNTER,
            provenance=Provenance.COUNTER,
            name=f"CPU time of process {pid} and its descendants ({len(self.cpus)} logical CPUs)",
            method="psutil.Process.cpu_times() (user + system) over the process tree",
            unit="s",
            update_period_s=clock_tick_s(),
        )

    def read(self) -> float:
        return self._tree() / max(len(self.cpus), 1)
