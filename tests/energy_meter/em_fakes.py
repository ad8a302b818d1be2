"""FAKE hardware and synthetic sources for the energy-meter tests.

This machine has no GPU and no RAPL, so the hardware is FAKED here, and only this: a FAKE
NVML module (``FakeNvml``, injected with ``nvml=``), FAKE RAPL sysfs trees written under
``tmp_path`` (``RaplTree``) and a FAKE ``torch`` module whose CUDA has queued work
(``FakeTorch``, injected with ``cuda_modules=``). ``SyntheticPower``/``SyntheticCounter``/
``SyntheticBusy`` are sources following analytic curves, used to check the numerics.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

from energy_meter.provenance import Provenance
from energy_meter.sources.base import Quantity, Reading, Source, SourceInfo


class FakeClock:
    """A monotonic clock the test moves by hand."""

    def __init__(self, t: float = 1000.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, seconds: float) -> None:
        self.t += seconds


# --------------------------------------------------------------------------- FAKE RAPL
@dataclass
class RaplTree:
    """A FAKE /sys/class/powercap tree (flat, as the real one): write zones, set counters."""

    root: Path

    def zone(
        self,
        zone_id: str,
        name: str,
        energy_uj: int = 0,
        max_range_uj: int | None = 262_143_328_850,
    ) -> Path:
        path = self.root / zone_id
        path.mkdir(parents=True, exist_ok=True)
        (path / "name").write_text(name + "\n")
        (path / "energy_uj").write_text(f"{energy_uj}\n")
        if max_range_uj is not None:
            (path / "max_energy_range_uj").write_text(f"{max_range_uj}\n")
        return path

    def set(self, zone_id: str, energy_uj: int) -> None:
        (self.root / zone_id / "energy_uj").write_text(f"{energy_uj}\n")

    def two_sockets(self) -> RaplTree:
        """Two packages, each with core, uncore and DRAM sub-zones, plus a psys zone."""
        for socket in (0, 1):
            self.zone(f"intel-rapl:{socket}", f"package-{socket}", 1_000_000 * (socket + 1))
            self.zone(f"intel-rapl:{socket}:0", "core", 500_000)
            self.zone(f"intel-rapl:{socket}:1", "uncore", 100_000)
            self.zone(f"intel-rapl:{socket}:2", "dram", 300_000)
        self.zone("intel-rapl:2", "psys", 9_000_000)
        return self


# --------------------------------------------------------------------------- FAKE NVML
NOT_SUPPORTED, NO_PERMISSION, DRIVER_NOT_LOADED, LIBRARY_NOT_FOUND, GPU_IS_LOST = 3, 4, 9, 12, 15
FUNCTION_NOT_FOUND, NOT_FOUND = 13, 6
_MESSAGES = {
    NOT_SUPPORTED: "Not Supported",
    NO_PERMISSION: "Insufficient Permissions",
    DRIVER_NOT_LOADED: "Driver Not Loaded",
    LIBRARY_NOT_FOUND: "NVML Shared Library Not Found",
    FUNCTION_NOT_FOUND: "Function Not Found",
    GPU_IS_LOST: "GPU is lost",
}


class FakeNVMLError(Exception):
    """Mimics pynvml.NVMLError: carries the NVML return code in ``value``."""

    def __init__(self, value: int) -> None:
        super().__init__(value)
        self.value = value

    def __str__(self) -> str:
        return _MESSAGES.get(self.value, f"NVML Error with code {self.value}")


@dataclass
class FakeGpu:
    """One FAKE GPU. Power follows ``power_w(t)``; the counter is its exact integral."""

    name: str = "NVIDIA FAKE A100"
    uuid: str = "GPU-aaaaaaaa-0000"
    power_w: Callable[[float], float] = lambda t: 100.0
    energy_w_integral: Callable[[float, float], float] | None = None
    has_counter: bool = True
    has_power: bool = True
    mig: bool | None = False  # None: GPU not MIG-capable (GetMigMode not supported)
    arch: int = 7  # NVML_DEVICE_ARCH_AMPERE
    util: int = 40
    lost_after: int | None = None  # reads before the GPU "falls off the bus"
    fail_reads: set[int] = field(default_factory=set)  # read numbers that fail once
    reads: int = 0
    start_mj: float = 5_000_000.0
    #: NVML call name -> error code this GPU raises on it (e.g. GetUUID: NO_PERMISSION)
    fail_calls: dict[str, int] = field(default_factory=dict)
    mig_slices: tuple[str, ...] = ()  # MIG instance UUIDs (MIG-...) of this GPU
    counter_offset_mj: float = 0.0  # set negative to simulate a counter reset


@dataclass(frozen=True)
class FakeMigSlice:
    """A FAKE MIG instance handle: knows its physical GPU."""

    uuid: str
    parent: FakeGpu


class FakeNvml:
    """A FAKE stand-in for the pynvml module, driven by a clock."""

    NVMLError = FakeNVMLError
    NVML_ERROR_NOT_SUPPORTED = NOT_SUPPORTED
    NVML_ERROR_LIBRARY_NOT_FOUND = LIBRARY_NOT_FOUND
    NVML_ERROR_DRIVER_NOT_LOADED = DRIVER_NOT_LOADED
    NVML_ERROR_GPU_IS_LOST = GPU_IS_LOST
    NVML_DEVICE_MIG_ENABLE = 1
    NVML_DEVICE_ARCH_AMPERE = 7

    def __init__(
        self,
        gpus: list[FakeGpu],
        clock: Callable[[], float],
        init_error: int | None = None,
        fail: dict[str, int] | None = None,
        missing: frozenset[str] = frozenset(),
    ):
        self.gpus = gpus
        self.clock = clock
        self.t0 = clock()
        self.init_error = init_error
        self.fail = dict(fail or {})  # module-level call name -> error code (e.g. GetCount)
        self.missing = missing  # functions this (old) nvidia-ml-py does not have
        self.initialised = 0
        self.shutdowns = 0

    def __getattribute__(self, name: str):
        if name.startswith("nvml") and name in object.__getattribute__(self, "missing"):
            raise AttributeError(name)
        return object.__getattribute__(self, name)

    def _check(self, call: str, gpu: FakeGpu | None = None) -> None:
        code = self.fail.get(call) if gpu is None else gpu.fail_calls.get(call)
        if code is not None:
            raise FakeNVMLError(code)

    def nvmlInit(self) -> None:
        if self.init_error is not None:
            raise FakeNVMLError(self.init_error)
        self.initialised += 1

    def nvmlShutdown(self) -> None:
        self.shutdowns += 1

    def nvmlDeviceGetCount(self) -> int:
        self._check("nvmlDeviceGetCount")
        return len(self.gpus)

    def nvmlDeviceGetHandleByIndex(self, index: int) -> FakeGpu:
        self._check("nvmlDeviceGetHandleByIndex", self.gpus[index])
        return self.gpus[index]

    def nvmlDeviceGetHandleByUUID(self, uuid: str) -> FakeGpu | FakeMigSlice:
        for gpu in self.gpus:
            if gpu.uuid == uuid:
                return gpu
            if uuid in gpu.mig_slices:
                return FakeMigSlice(uuid, gpu)
        raise FakeNVMLError(NOT_FOUND)

    def nvmlDeviceGetDeviceHandleFromMigDeviceHandle(self, mig: FakeMigSlice) -> FakeGpu:
        return mig.parent

    def nvmlDeviceGetName(self, gpu: FakeGpu) -> bytes:
        self._check("nvmlDeviceGetName", gpu)
        return gpu.name.encode()  # older pynvml returns bytes

    def nvmlDeviceGetUUID(self, gpu: FakeGpu) -> str:
        self._check("nvmlDeviceGetUUID", gpu)
        return gpu.uuid

    def nvmlDeviceGetMigMode(self, gpu: FakeGpu) -> list[int]:
        if gpu.mig is None:
            raise FakeNVMLError(NOT_SUPPORTED)
        return [int(gpu.mig), int(gpu.mig)]

    def nvmlDeviceGetArchitecture(self, gpu: FakeGpu) -> int:
        return gpu.arch

    def _read(self, gpu: FakeGpu) -> None:
        gpu.reads += 1
        if gpu.lost_after is not None and gpu.reads > gpu.lost_after:
            raise FakeNVMLError(GPU_IS_LOST)
        if gpu.reads in gpu.fail_reads:
            raise FakeNVMLError(GPU_IS_LOST)

    def nvmlDeviceGetTotalEnergyConsumption(self, gpu: FakeGpu) -> int:
        if not gpu.has_counter:
            raise FakeNVMLError(NOT_SUPPORTED)
        self._check("nvmlDeviceGetTotalEnergyConsumption", gpu)
        self._read(gpu)
        t = self.clock()
        if gpu.energy_w_integral is not None:
            joules = gpu.energy_w_integral(self.t0, t)
        else:
            joules = gpu.power_w(t) * (t - self.t0)  # constant power
        return int(gpu.start_mj + gpu.counter_offset_mj + joules * 1000.0)

    def nvmlDeviceGetPowerUsage(self, gpu: FakeGpu) -> int:
        if not gpu.has_power:
            raise FakeNVMLError(NOT_SUPPORTED)
        self._check("nvmlDeviceGetPowerUsage", gpu)
        self._read(gpu)
        return round(gpu.power_w(self.clock()) * 1000.0)

    def nvmlDeviceGetUtilizationRates(self, gpu: FakeGpu) -> SimpleNamespace:
        self._check("nvmlDeviceGetUtilizationRates", gpu)
        return SimpleNamespace(gpu=gpu.util, memory=10)


# --------------------------------------------------------------------------- synthetic
class SyntheticPower(Source):
    """A gauge following ``power(t)`` watts on ``clock`` (for integration accuracy tests)."""

    def __init__(self, power: Callable[[float], float], clock: Callable[[], float],
                 device: str = "gpu:9", update_period_s: float | None = None) -> None:
        self.power = power
        self.clock = clock
        self.info = SourceInfo(device, "gpu", Quantity.ENERGY, Reading.GAUGE, Provenance.INTEGRATED,
                               "synthetic power", "synthetic", "W", update_period_s=update_period_s)

    def read(self) -> float:
        return self.power(self.clock())


class SyntheticCounter(Source):
    """A counter whose value is ``energy(t)`` joules, optionally quantised to update steps."""

    def __init__(self, energy: Callable[[float], float], clock: Callable[[], float],
                 device: str = "cpu:9", kind: str = "cpu", update_period_s: float | None = None,
                 step_s: float | None = None) -> None:
        self.energy = energy
        self.clock = clock
        self.step_s = step_s
        self.info = SourceInfo(device, kind, Quantity.ENERGY, Reading.COUNTER, Provenance.COUNTER,
                               "synthetic counter", "synthetic", "J", update_period_s=update_period_s)

    def read(self) -> float:
        t = self.clock()
        if self.step_s:
            t = math.floor(t / self.step_s) * self.step_s
        return self.energy(t)


class SyntheticBusy(Source):
    """System-wide CPU busy seconds per CPU at a constant ``fraction`` busy (``cpu:all``)."""

    def __init__(self, fraction: float, clock: Callable[[], float]) -> None:
        self.fraction = fraction
        self.clock = clock
        self.info = SourceInfo("cpu:all", "cpu", Quantity.UTILIZATION, Reading.COUNTER, Provenance.COUNTER,
                               "synthetic CPU utilisation", "synthetic", "s")

    def read(self) -> float:
        return self.fraction * self.clock()


# --------------------------------------------------------------------------- FAKE torch.cuda
class FakeCuda:
    """A FAKE ``torch.cuda``: ``queued_s`` seconds of GPU work finish at ``synchronize()``.

    Synchronising advances ``clock`` by the queued time, as a real host thread blocks while
    the GPU drains its queue; the FAKE GPUs' energy follows the same clock.
    """

    def __init__(self, clock: FakeClock, initialised: bool = True) -> None:
        self.clock = clock
        self.initialised = initialised
        self.queued_s = 0.0
        self.synchronised: list[int | None] = []

    def is_available(self) -> bool:
        return True

    def is_initialized(self) -> bool:
        return self.initialised

    def synchronize(self, device: int | None = None) -> None:
        self.synchronised.append(device)
        self.clock.advance(self.queued_s)
        self.queued_s = 0.0


class FakeTorch:
    """A FAKE ``torch`` module holding only ``cuda``."""

    def __init__(self, cuda: FakeCuda) -> None:
        self.cuda = cuda
