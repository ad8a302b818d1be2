"""energy-meter: GPU (NVML) and CPU (RAPL, or an estimate) energy of ML workloads.

Every figure carries its provenance (``counter``, ``integrated``, ``estimated`` or
``unavailable`` with a reason); idle power is measured separately so results give gross,
idle and net energy. Quick start::

    from energy_meter import EnergyMeter
    with EnergyMeter() as meter:
        meter.measure_idle(seconds=10)
        meter.begin("episode-1"); ...; result = meter.end("episode-1")
    print(result.total.net_energy_j)
"""

from energy_meter.errors import (
    BaselineMismatchError,
    BusyBaselineError,
    ConfigError,
    CounterDiscontinuity,
    EnergyMeterError,
    OutputError,
    ResultFormatError,
    SourceReadError,
    SourceUnavailableError,
    UnknownDeviceError,
    WindowError,
)
from energy_meter.idle import IdleBaseline
from energy_meter.meter import EnergyMeter, WindowHandle
from energy_meter.provenance import Provenance
from energy_meter.result import DeviceResult, Figure, TotalResult, WindowResult

__version__ = "0.1.0"

__all__ = [
    "BaselineMismatchError",
    "BusyBaselineError",
    "ConfigError",
    "CounterDiscontinuity",
    "DeviceResult",
    "EnergyMeter",
    "EnergyMeterError",
    "Figure",
    "IdleBaseline",
    "OutputError",
    "Provenance",
    "ResultFormatError",
    "SourceReadError",
    "SourceUnavailableError",
    "TotalResult",
    "UnknownDeviceError",
    "WindowError",
    "WindowHandle",
    "WindowResult",
    "__version__",
]
