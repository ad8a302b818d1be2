"""Named, possibly overlapping windows, and the figures one window gets from the traces."""

from __future__ import annotations

from bisect import bisect_left, bisect_right
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime

from energy_meter.errors import WindowError
from energy_meter.idle import IdleBaseline
from energy_meter.provenance import Provenance
from energy_meter.result import DeviceResult, Figure, WindowResult, build_totals, subtract
from energy_meter.sources.base import Quantity, Reading, Unavailable
from energy_meter.trace import Trace

#: A counter difference over fewer updates than this is flagged approximate.
EXACT_UPDATES = 10


@dataclass(frozen=True)
class OpenWindow:
    """A window that was begun: its key, display name and start (monotonic and wall clock).

    ``overlaps`` collects the names of the other user windows open at the same time.
    """

    key: str
    name: str
    t0: float
    wall0: datetime
    user: bool = True
    overlaps: set[str] = field(default_factory=set, compare=False)


class WindowRegistry:
    """The open windows by key. Not thread-safe on its own: the meter holds a lock."""

    def __init__(self) -> None:
        self._open: dict[str, OpenWindow] = {}

    def __contains__(self, key: str) -> bool:
        return key in self._open

    @property
    def names(self) -> list[str]:
        """Keys of the open windows, in the order they were begun."""
        return list(self._open)

    def begin(self, key: str, t0: float, name: str | None = None, user: bool = True) -> OpenWindow:
        """Open window ``key`` at ``t0``; :class:`WindowError` if it is already open.

        ``user`` windows record each other in ``overlaps`` (the whole-run and idle windows
        are not user windows).
        """
        if key in self._open:
            raise WindowError(
                f"window {key!r} is already open; end it first or choose another name"
            )
        window = OpenWindow(key, key if name is None else name, t0, datetime.now(UTC), user)
        if user:
            for other in self._open.values():
                if other.user:
                    other.overlaps.add(window.name)
                    window.overlaps.add(other.name)
        self._open[key] = window
        return window

    def get(self, key: str) -> OpenWindow:
        """The open window ``key`` (KeyError if it is not open)."""
        return self._open[key]

    def end(self, key: str) -> OpenWindow:
        """Close window ``key``; :class:`WindowError` if it was never begun (or already ended)."""
        window = self._open.pop(key, None)
        if window is None:
            open_names = ", ".join(repr(k) for k in self._open) or "none"
            raise WindowError(
                f"cannot end window {key!r}: it was never begun or has already ended "
                f"(open windows: {open_names})"
            )
        return window


@dataclass(frozen=True)
class ChannelValue:
    """What one trace says about one window, before it becomes result figures."""

    amount: float | None  # J for energy channels, busy seconds or %-seconds for utilisation
    provenance: Provenance
    approximate: bool
    note: str | None
    samples: int


def _unavailable(reason: str, samples: int = 0) -> ChannelValue:
    return ChannelValue(None, Provenance.UNAVAILABLE, False, reason, samples)


def analyse(trace: Trace, t0: float, t1: float) -> ChannelValue:
    """The window [t0, t1] of one trace: its amount (counter difference or integral), with flags."""
    info = trace.info
    duration = t1 - t0
    samples = _samples_between(trace, t0, t1)
    if trace.dropped is not None and trace.dropped[0] <= t1:
        reason = trace.dropped[1]
        last = trace.times[-1] if trace.times else None
        if (
            info.quantity is Quantity.ENERGY and last is not None and trace.covers(t0, t0)
            and last > t0 and trace.break_between(t0, last) is None
        ):
            partial = trace.cumulative_at(last) - trace.cumulative_at(t0)
            reason += f" (until then, {last - t0:.3g} s into the window: {partial:.6g} J)"
        return _unavailable(reason, samples)
    if not trace.covers(t0, t1):
        return _unavailable("no reading of this source covers the window", samples)
    broken = trace.break_between(t0, t1)
    if broken is not None:
        return _unavailable(f"readings across the window are not comparable: {broken}", samples)
    amount = trace.cumulative_at(t1) - trace.cumulative_at(t0)
    if info.reading is Reading.COUNTER and amount < 0:
        return _unavailable("the counter decreased over the window", samples)
    notes: list[str] = []
    approximate = False
    resolution = trace.resolution()
    if resolution is not None:
        period, how = resolution.period_s, resolution.how
        if info.reading is Reading.COUNTER and duration < period:
            approximate = True
            amount, note = _short_counter_window(trace, t0, t1, period)
            notes.append(
                f"window ({duration:.3g} s) is shorter than the counter's {how} update period "
                f"({period:.3g} s): {note}"
            )
        elif info.reading is Reading.COUNTER and duration < EXACT_UPDATES * period:
            approximate = True
            notes.append(
                f"window spans only {duration / period:.1f} updates of the counter ({how} "
                f"period {period:.3g} s): each end may miss up to one update's energy "
                f"(about +-{100 * period / duration:.0f} % at steady power)"
            )
        elif info.reading is Reading.GAUGE and duration < period:
            approximate = True
            notes.append(
                f"window ({duration:.3g} s) is shorter than the {how} averaging period of the "
                f"readings ({period:.3g} s): readings lag the true value"
            )
    errors = trace.errors_between(t0, t1)
    if errors:
        if info.reading is Reading.GAUGE:
            approximate = True
            notes.append(f"{errors} failed read(s) in the window, interpolated across")
        else:
            notes.append(f"{errors} failed read(s) in the window; the counter difference is unaffected")
    return ChannelValue(amount, info.provenance, approximate, "; ".join(notes) or None, samples)


def _samples_between(trace: Trace, t0: float, t1: float) -> int:
    return bisect_right(trace.times, t1) - bisect_left(trace.times, t0)


def _short_counter_window(trace: Trace, t0: float, t1: float, period: float) -> tuple[float, str]:
    """A window shorter than the update period: mean rate over the preceding updates x duration."""
    duration = t1 - t0
    start = max(t1 - EXACT_UPDATES * period, trace.times[0])
    last_break = trace.last_break_before(t1)
    if last_break is not None:
        start = max(start, last_break)
    span = t1 - start
    if span <= duration:
        return trace.cumulative_at(t1) - trace.cumulative_at(t0), "counter difference, quantised"
    rate = (trace.cumulative_at(t1) - trace.cumulative_at(start)) / span
    return rate * duration, f"mean rate over the preceding {span:.3g} s x window duration"


def _figure(value: ChannelValue, scale: float, unit: str) -> Figure:
    if value.amount is None:
        return Figure.unavailable(unit, value.note or "unavailable")
    return Figure(value.amount * scale, unit, value.provenance, value.approximate, value.note)


def _device_result(
    trace: Trace, value: ChannelValue, duration: float, idle: IdleBaseline | None
) -> DeviceResult:
    info = trace.info
    energy = _figure(value, 1.0, "J")
    mean_power = energy.scaled(1.0 / duration, "W") if duration > 0 else Figure.unavailable("W", "zero-length window")
    if idle is None:
        reason = "no idle baseline: call measure_idle() or pass idle= to EnergyMeter"
        idle_power = Figure.unavailable("W", reason)
    else:
        idle_power = idle.power(info.device)
    idle_energy = idle_power.scaled(duration, "J")
    return DeviceResult(
        device=info.device,
        kind=info.kind,
        name=info.name,
        method=info.method,
        samples=value.samples,
        energy_j=energy,
        mean_power_w=mean_power,
        idle_power_w=idle_power,
        idle_energy_j=idle_energy,
        net_energy_j=subtract(energy, idle_energy, "J"),
    )


def _unavailable_device(entry: Unavailable) -> DeviceResult:
    reason = entry.reason if entry.fix is None else f"{entry.reason}. Fix: {entry.fix}"
    j, w = Figure.unavailable("J", reason), Figure.unavailable("W", reason)
    return DeviceResult(entry.device, entry.kind, entry.name, "none", 0, j, w, w, j, j)


def _utilization(trace: Trace, value: ChannelValue, duration: float) -> Figure:
    if duration <= 0:
        return Figure.unavailable("%", "zero-length window")
    # counters hold busy seconds per CPU, gauges hold percent
    scale = (100.0 if trace.info.reading is Reading.COUNTER else 1.0) / duration
    figure = _figure(value, scale, "%")
    if figure.value is not None:
        figure = Figure(min(max(figure.value, 0.0), 100.0), "%", figure.provenance,
                        figure.approximate, figure.note)
    return figure


def summarise_window(
    window: OpenWindow,
    t1: float,
    *,
    origin: float,
    traces: Mapping[str, Trace],
    unavailable: Sequence[Unavailable],
    idle: IdleBaseline | None,
    rate_hz: float,
    period_s: float,
    notes: Sequence[str] = (),
) -> WindowResult:
    """Build the :class:`WindowResult` of ``window`` ending at ``t1`` (caller holds the lock)."""
    duration = t1 - window.t0
    devices: list[DeviceResult] = []
    utilization: dict[str, Figure] = {}
    for trace in traces.values():
        value = analyse(trace, window.t0, t1)
        if trace.info.quantity is Quantity.ENERGY:
            devices.append(_device_result(trace, value, duration, idle))
        else:
            utilization[trace.info.device] = _utilization(trace, value, duration)
    all_notes = list(notes)
    for entry in unavailable:
        if entry.affects_totals:
            devices.append(_unavailable_device(entry))
        else:
            all_notes.append(f"{entry.device} not measured: {entry.reason}")
    if any(d.energy_j.provenance is Provenance.ESTIMATED for d in devices):
        all_notes.append("CPU figures are estimates from utilisation, not measurements")
    return WindowResult(
        name=window.name,
        started_at=window.wall0.isoformat(),
        start_s=window.t0 - origin,
        duration_s=duration,
        devices=tuple(devices),
        totals=build_totals(devices),
        utilization=utilization,
        rate_hz=rate_hz,
        period_s=period_s,
        idle_baseline=None if idle is None else idle.reference,
        notes=tuple(all_notes),
    )
