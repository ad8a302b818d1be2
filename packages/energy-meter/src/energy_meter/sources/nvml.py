"""NVIDIA GPUs through NVML (the ``pynvml`` module of nvidia-ml-py).

Energy comes from ``nvmlDeviceGetTotalEnergyConsumption`` (millijoules since driver load,
Volta and newer) where the GPU supports it, else from polling ``nvmlDeviceGetPowerUsage``
(on Ampere and newer a 1-second average). Devices follow ``CUDA_VISIBLE_DEVICES``: ``gpu:K``
is the K-th GPU CUDA sees, the one PyTorch calls ``cuda:K``. MIG-enabled GPUs and MIG
slices are reported as unavailable: NVML has no per-slice power or energy.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Any

from energy_meter.errors import SourceReadError, UnknownDeviceError
from energy_meter.provenance import Provenance
from energy_meter.sources.base import Discovery, Quantity, Reading, Source, SourceInfo, Unavailable

#: NVML power readings are averaged over one second on Ampere and newer.
AMPERE_POWER_AVERAGE_S = 1.0
MIG_REASON = (
    "MIG mode is enabled: NVML reports power and energy only for the whole physical GPU, "
    "shared by all its MIG slices, so no slice can be measured on its own"
)


def load_nvml() -> ModuleType | None:
    """The ``pynvml`` module, or None when nvidia-ml-py is not installed."""
    try:
        import pynvml
    except ImportError:
        return None
    return pynvml


def _text(value: Any) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


def _error_code(nvml: ModuleType, err: BaseException) -> int | None:
    return getattr(err, "value", None) if isinstance(err, nvml.NVMLError) else None


@dataclass(frozen=True)
class VisibleGpu:
    """One GPU as CUDA numbers it: ``cuda_index`` K, NVML index, or a MIG slice."""

    cuda_index: int
    nvml_index: int | None  # None for a MIG slice
    token: str  # the CUDA_VISIBLE_DEVICES entry, or the index when unset


def visible_gpus(
    env_value: str | None, uuids: Sequence[str]
) -> tuple[list[VisibleGpu], list[str]]:
    """Map ``CUDA_VISIBLE_DEVICES`` onto NVML indices (``uuids[i]`` is NVML device i's UUID).

    Like CUDA, parsing stops at the first entry that names no device. Returns the visible
    GPUs in CUDA order and notes on ignored entries.
    """
    if env_value is None:
        return [VisibleGpu(i, i, str(i)) for i in range(len(uuids))], []
    visible: list[VisibleGpu] = []
    notes: list[str] = []
    seen: set[int] = set()
    for raw in env_value.split(","):
        token = raw.strip()
        if not token:
            break
        nvml_index: int | None
        if token.startswith("MIG-"):
            visible.append(VisibleGpu(len(visible), None, token))
            continue
        if token.lstrip("-").isdigit():
            nvml_index = int(token)
            if not 0 <= nvml_index < len(uuids):
                notes.append(
                    f"CUDA_VISIBLE_DEVICES entry {token!r} names no GPU (NVML sees "
                    f"{len(uuids)}); CUDA ignores it and every entry after it"
                )
                break
        else:
            matches = [i for i, uuid in enumerate(uuids) if uuid.startswith(token)]
            if len(matches) != 1:
                notes.append(
                    f"CUDA_VISIBLE_DEVICES entry {token!r} matches "
                    f"{'no' if not matches else 'more than one'} GPU UUID; CUDA ignores it "
                    "and every entry after it"
                )
                break
            nvml_index = matches[0]
        if nvml_index in seen:
            notes.append(f"CUDA_VISIBLE_DEVICES names GPU {token!r} twice; CUDA stops there")
            break
        seen.add(nvml_index)
        visible.append(VisibleGpu(len(visible), nvml_index, token))
    return visible, notes


class _NvmlChannel(Source):
    """Shared read wrapper: NVML errors become :class:`SourceReadError`."""

    def __init__(self, nvml: ModuleType, handle: Any, info: SourceInfo) -> None:
        self._nvml = nvml
        self._handle = handle
        self.info = info

    def _call(self, fn_name: str) -> Any:
        try:
            return getattr(self._nvml, fn_name)(self._handle)
        except self._nvml.NVMLError as err:
            raise SourceReadError(f"{self.info.device}: {fn_name} failed: {err}") from err


class NvmlEnergyCounter(_NvmlChannel):
    """Total energy counter (mJ) of one GPU, in J."""

    def read(self) -> float:
        return self._call("nvmlDeviceGetTotalEnergyConsumption") / 1000.0


class NvmlPower(_NvmlChannel):
    """Power draw (mW) of one GPU, in W."""

    def read(self) -> float:
        return self._call("nvmlDeviceGetPowerUsage") / 1000.0


class NvmlUtilization(_NvmlChannel):
    """GPU utilisation in percent (share of time a kernel ran over NVML's sample period)."""

    def read(self) -> float:
        return float(self._call("nvmlDeviceGetUtilizationRates").gpu)


def _supported(nvml: ModuleType, fn_name: str, handle: Any) -> tuple[bool, str | None]:
    try:
        getattr(nvml, fn_name)(handle)
    except nvml.NVMLError as err:
        return False, str(err)
    return True, None


def _mig_enabled(nvml: ModuleType, handle: Any) -> bool:
    try:
        current, _pending = nvml.nvmlDeviceGetMigMode(handle)
    except nvml.NVMLError:
        return False  # not a MIG-capable GPU
    return current == nvml.NVML_DEVICE_MIG_ENABLE


def _is_ampere_or_newer(nvml: ModuleType, handle: Any) -> bool | None:
    try:
        return nvml.nvmlDeviceGetArchitecture(handle) >= nvml.NVML_DEVICE_ARCH_AMPERE
    except (nvml.NVMLError, AttributeError):
        return None


def discover_nvml(
    gpus: str | Sequence[int] = "auto",
    nvml: ModuleType | None = None,
    environ: Mapping[str, str] | None = None,
) -> Discovery:
    """Energy and utilisation sources of the visible GPUs selected by ``gpus``.

    ``gpus`` is ``"auto"`` (every visible GPU) or a list of CUDA indices. ``nvml`` replaces
    the ``pynvml`` module (tests pass a fake). Raises :class:`UnknownDeviceError` for an
    index that is not visible.
    """
    environ = os.environ if environ is None else environ
    found = Discovery()
    requested = None if isinstance(gpus, str) else list(gpus)
    nvml = load_nvml() if nvml is None else nvml
    if nvml is None:
        reason = "nvidia-ml-py is not installed (pip install nvidia-ml-py)"
        return _no_gpus(found, reason, requested)
    try:
        nvml.nvmlInit()
    except nvml.NVMLError as err:
        reason = f"NVML could not start: {err}"
        if _error_code(nvml, err) in (
            getattr(nvml, "NVML_ERROR_LIBRARY_NOT_FOUND", None),
            getattr(nvml, "NVML_ERROR_DRIVER_NOT_LOADED", None),
        ):
            reason += " (no NVIDIA driver here, or libnvidia-ml.so is not mounted into this container)"
        return _no_gpus(found, reason, requested)
    found.closers.append(nvml.nvmlShutdown)
    count = nvml.nvmlDeviceGetCount()
    handles = [nvml.nvmlDeviceGetHandleByIndex(i) for i in range(count)]
    uuids = [_text(nvml.nvmlDeviceGetUUID(h)) for h in handles]
    visible, notes = visible_gpus(environ.get("CUDA_VISIBLE_DEVICES"), uuids)
    found.notes.extend(notes)
    if len([g for g in visible if g.nvml_index is not None]) > 1 and (
        environ.get("CUDA_DEVICE_ORDER") != "PCI_BUS_ID"
    ):
        found.notes.append(
            "CUDA_DEVICE_ORDER is not PCI_BUS_ID: CUDA may number GPUs fastest-first while "
            "NVML uses PCI order; set CUDA_DEVICE_ORDER=PCI_BUS_ID so gpu:K is cuda:K"
        )
    if requested is not None:
        valid = [g.cuda_index for g in visible]
        for index in requested:
            if index not in valid:
                found.close()
                raise UnknownDeviceError(
                    f"unknown GPU index {index}: valid choices are "
                    f"{', '.join(map(str, valid)) if valid else 'none (no GPU is visible)'}"
                    f" (CUDA_VISIBLE_DEVICES={environ.get('CUDA_VISIBLE_DEVICES', '<unset>')})"
                )
        visible = [g for g in visible if g.cuda_index in requested]
    if not visible:
        found.unavailable.append(
            Unavailable(
                "gpu", "gpu", "NVIDIA GPU",
                f"NVML sees {count} GPU(s), none visible to CUDA here", affects_totals=False,
            )
        )
    for gpu in visible:
        _add_gpu(found, nvml, gpu, handles, uuids)
    return found


def _no_gpus(found: Discovery, reason: str, requested: list[int] | None) -> Discovery:
    if requested:
        raise UnknownDeviceError(
            f"unknown GPU index {requested[0]}: no GPU can be opened here ({reason})"
        )
    found.unavailable.append(Unavailable("gpu", "gpu", "NVIDIA GPU", reason, affects_totals=False))
    return found


def _add_gpu(
    found: Discovery,
    nvml: ModuleType,
    gpu: VisibleGpu,
    handles: Sequence[Any],
    uuids: Sequence[str],
) -> None:
    device = f"gpu:{gpu.cuda_index}"
    if gpu.nvml_index is None:
        found.unavailable.append(
            Unavailable(device, "gpu", f"MIG slice {gpu.token}", MIG_REASON)
        )
        return
    handle = handles[gpu.nvml_index]
    name = f"{_text(nvml.nvmlDeviceGetName(handle))} (NVML {gpu.nvml_index}, {uuids[gpu.nvml_index]})"
    if _mig_enabled(nvml, handle):
        found.unavailable.append(
            Unavailable(device, "gpu", name, MIG_REASON,
                        fix=f"disable MIG to measure this GPU: sudo nvidia-smi -i {gpu.nvml_index} -mig 0")
        )
        return
    counter_ok, counter_err = _supported(nvml, "nvmlDeviceGetTotalEnergyConsumption", handle)
    if counter_ok:
        info = SourceInfo(
            device, "gpu", Quantity.ENERGY, Reading.COUNTER, Provenance.COUNTER, name,
            "NVML total energy counter (nvmlDeviceGetTotalEnergyConsumption)", "J",
        )
        found.sources.append(NvmlEnergyCounter(nvml, handle, info))
    else:
        power_ok, power_err = _supported(nvml, "nvmlDeviceGetPowerUsage", handle)
        if not power_ok:
            found.unavailable.append(
                Unavailable(device, "gpu", name,
                            f"neither the energy counter ({counter_err}) nor power readings "
                            f"({power_err}) are supported")
            )
        else:
            ampere = _is_ampere_or_newer(nvml, handle)
            notes = [f"no energy counter ({counter_err}): power readings are integrated"]
            if ampere:
                notes.append("power readings are 1 s averages on this GPU (Ampere or newer)")
            info = SourceInfo(
                device, "gpu", Quantity.ENERGY, Reading.GAUGE, Provenance.INTEGRATED, name,
                "NVML power polling (nvmlDeviceGetPowerUsage), trapezoidal integration", "W",
                update_period_s=AMPERE_POWER_AVERAGE_S if ampere else None,
                notes=tuple(notes),
            )
            found.sources.append(NvmlPower(nvml, handle, info))
    util_ok, util_err = _supported(nvml, "nvmlDeviceGetUtilizationRates", handle)
    if util_ok:
        info = SourceInfo(
            device, "gpu", Quantity.UTILIZATION, Reading.GAUGE, Provenance.INTEGRATED, name,
            "NVML utilisation (nvmlDeviceGetUtilizationRates), time mean", "%",
        )
        found.sources.append(NvmlUtilization(nvml, handle, info))
    else:
        found.notes.append(f"{device}: utilisation not available ({util_err})")
