"""Typed errors. Each message names the problem and, where there is a choice, the valid ones."""

from __future__ import annotations


class EnergyMeterError(Exception):
    """Base class of every error energy-meter raises on purpose."""


class ConfigError(EnergyMeterError, ValueError):
    """A bad argument: a non-positive sampling rate, an unknown option value, ..."""


class UnknownDeviceError(ConfigError, LookupError):
    """A device index or id that does not exist here."""


class SourceUnavailableError(EnergyMeterError):
    """A source that was asked for explicitly cannot be used (e.g. ``cpu="rapl"`` without RAPL)."""

    def __init__(self, message: str, fix: str | None = None) -> None:
        super().__init__(message if fix is None else f"{message}. Fix: {fix}")
        self.reason = message
        self.fix = fix


class SourceReadError(EnergyMeterError):
    """One read of a source failed (an NVML error, an unreadable sysfs file)."""


class CounterDiscontinuity(SourceReadError):
    """A counter jumped in a way that cannot be corrected (it went backwards with no known range).

    ``value`` is the source's reading after the jump; readings before and after it are not
    comparable, so windows spanning it are reported as unavailable.
    """

    def __init__(self, message: str, value: float) -> None:
        super().__init__(message)
        self.value = value


class BaselineMismatchError(ConfigError):
    """An idle baseline measured on another host or another device than the one measured now."""


class BusyBaselineError(EnergyMeterError):
    """An idle baseline taken while the CPUs were busy with other work (``baseline`` has it)."""

    def __init__(self, message: str, baseline: object) -> None:
        super().__init__(message)
        self.baseline = baseline


class WindowError(EnergyMeterError):
    """Misuse of measurement windows: ending one never begun, beginning one twice, meter not running."""


class OutputError(EnergyMeterError, OSError):
    """A result could not be written to the path given."""


class ResultFormatError(EnergyMeterError, ValueError):
    """A JSON document is not an energy-meter result of a supported format/version."""
