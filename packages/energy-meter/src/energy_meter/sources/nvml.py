"""NVIDIA GPUs through NVML (the ``pynvml`` module of nvidia-ml-py).

Energy comes from ``nvmlDeviceGetTotalEnergyConsumption`` (millijoules since driver load,
Volta and newer) where the GPU supports it, else from polling ``nvmlDeviceGetPowerUsage``
(on Ampere and newer a 1-second average). Devices follow ``CUDA_VISIBLE_DEVICES``: ``gpu:K``
is the K-th GPU CUDA sees, the one PyTorch calls ``cuda:K``. NVML has no per-slice power
or energy, so a MIG-enabled GPU, or a MIG slice named in ``CUDA_VISIBLE_DEVICES``, is
measured as its whole physical GPU (as Zeus does), and the figure says it covers all the
GPU's instances. Discovery never stops at one NVML error: a GPU that cannot be opened,
named or identified (permission-restricted clusters, old drivers without a function) is
reported unavailable with the error, and every other device is still measured. An energy
counter that goes backwards (driver reload, GPU reset) is a reported break, not a low figure.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Any

from energy_meter.errors import CounterDiscontinuity, SourceReadError, UnknownDeviceError
from energy_meter.provenance import Provenance
from energy_meter.sources.base import Discovery, Quantity, Reading, Source, SourceInfo, Unavailable

#: NVML power readings are averaged over one second on Ampere and newer.
AMPERE_POWER_AVERAGE_S = 1.0
MIG_REASON = (
    "MIG slice whose physical GPU NVML cannot find: NVML reports power and energy only for "
    "the whole physical GPU, shared by all its MIG slices"
)
MIG_NOTE = (
    "MIG mode is enabled: NVML has no per-instance energy, so this figure covers the whole "
    "physical GPU, all its MIG instances (other users' work on them included)"
)
ACCESS_FIX = (
    "ask the administrator for access to this GPU's /dev/nvidia* device, or leave it out "
    "with CUDA_VISIBLE_DEVICES or --gpus"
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


def nvml_call(nvml: ModuleType, fn_name: str, *args: Any) -> tuple[Any, str | None]:
    """``(result, None)``, or ``(None, reason)`` when the call fails or the function is missing.

    Old drivers raise NVML's "Function Not Found"; old nvidia-ml-py releases lack the
    function altogether. Both are reasons, never crashes.
    """
    fn = getattr(nvml, fn_name, None)
    if fn is None:
        return None, f"{fn_name} is not in this nvidia-ml-py"
    try:
        return fn(*args), None
    except nvml.NVMLError as err:
        return None, f"{fn_name} failed: {err}"


@dataclass(frozen=True)
class VisibleGpu:
    """One GPU as CUDA numbers it: ``cuda_index`` K, NVML index, or a MIG slice."""

    cuda_index: int
    nvml_index: int | None  # None for a MIG slice
    token: str  # the CUDA_VISIBLE_DEVICES entry, or the index when unset

    @property
    def by_uuid(self) -> bool:
        """Whether ``CUDA_VISIBLE_DEVICES`` named this GPU by UUID (no ordering ambiguity)."""
        return not self.token.lstrip("-").isdigit()


def visible_gpus(
    env_value: str | None, uuids: Sequence[str | None]
) -> tuple[list[VisibleGpu], list[str]]:
    """Map ``CUDA_VISIBLE_DEVICES`` onto NVML indices (``uuids[i]``: NVML device i's UUID,
    None where it could not be read).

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
            matches = [i for i, uuid in enumerate(uuids) if uuid is not None and uuid.startswith(token)]
            if len(matches) != 1:
                unknown = sum(uuid is None for uuid in uuids)
                notes.append(
                    f"CUDA_VISIBLE_DEVICES entry {token!r} matches "
                    f"{'no' if not matches else 'more than one'} GPU UUID; CUDA ignores it "
                    "and every entry after it"
                    + (f" ({unknown} GPU UUID(s) could not be read)" if unknown else "")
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
    """Total energy counter (mJ since the driver loaded) of one GPU, in J.

    The counter never wraps in practice (64-bit millijoules), so a decrease means it was
    reset (driver reload, GPU reset): that raises :class:`CounterDiscontinuity`, which the
    sampler records as a break, and windows across it are reported unavailable.
    """

    def __init__(self, nvml: ModuleType, handle: Any, info: SourceInfo) -> None:
        super().__init__(nvml, handle, info)
        self._last_mj: int | None = None

    def read(self) -> float:
        raw = self._call("nvmlDeviceGetTotalEnergyConsumption")
        last, self._last_mj = self._last_mj, raw
        if last is not None and raw < last:
            raise CounterDiscontinuity(
                f"{self.info.device}: NVML energy counter went backwards ({last} -> {raw} mJ): "
                "it was reset (driver reload or GPU reset)",
                raw / 1000.0,
            )
        return raw / 1000.0


class NvmlPower(_NvmlChannel):
    """Power draw (mW) of one GPU, in W."""

    def read(self) -> float:
        return self._call("nvmlDeviceGetPowerUsage") / 1000.0


class NvmlUtilization(_NvmlChannel):
    """GPU utilisation in percent (share of time a kernel ran over NVML's sample period)."""

    def read(self) -> float:
        return float(self._call("nvmlDeviceGetUtilizationRates").gpu)


def _supported(nvml: ModuleType, fn_name: str, handle: Any) -> tuple[bool, str | None]:
    _value, error = nvml_call(nvml, fn_name, handle)
    if error is None:
        return True, None
    return False, error.removeprefix(f"{fn_name} failed: ")


def _mig_enabled(nvml: ModuleType, handle: Any) -> bool:
    modes, error = nvml_call(nvml, "nvmlDeviceGetMigMode", handle)
    if error is not None:
        return False  # not a MIG-capable GPU (or a driver without MIG)
    return modes[0] == getattr(nvml, "NVML_DEVICE_MIG_ENABLE", 1)


def _is_ampere_or_newer(nvml: ModuleType, handle: Any) -> bool | None:
    arch, error = nvml_call(nvml, "nvmlDeviceGetArchitecture", handle)
    if error is not None or not hasattr(nvml, "NVML_DEVICE_ARCH_AMPERE"):
        return None
    return arch >= nvml.NVML_DEVICE_ARCH_AMPERE


def _mig_parent(nvml: ModuleType, token: str, uuids: Sequence[str | None]) -> int | None:
    """NVML index of the physical GPU of MIG slice ``token``, or None if NVML cannot say."""
    mig, error = nvml_call(nvml, "nvmlDeviceGetHandleByUUID", token)
    if error is not None:
        return None
    parent, error = nvml_call(nvml, "nvmlDeviceGetDeviceHandleFromMigDeviceHandle", mig)
    if error is not None:
        return None
    uuid, error = nvml_call(nvml, "nvmlDeviceGetUUID", parent)
    if error is not None:
        return None
    text = _text(uuid)
    return next((i for i, u in enumerate(uuids) if u == text), None)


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
    count, error = nvml_call(nvml, "nvmlDeviceGetCount")
    if error is not None:
        found.unavailable.append(
            Unavailable("gpu", "gpu", "NVIDIA GPU", f"NVML started but cannot count GPUs: {error}",
                        fix=ACCESS_FIX)
        )
        return found
    gpus_seen = [_open_gpu(nvml, i) for i in range(count)]
    uuids = [g.uuid for g in gpus_seen]
    visible, notes = visible_gpus(environ.get("CUDA_VISIBLE_DEVICES"), uuids)
    found.notes.extend(notes)
    physical = [g for g in visible if g.nvml_index is not None]
    if len(physical) > 1 and not all(g.by_uuid for g in physical) and (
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
    measured: dict[int, str] = {}  # NVML index -> the device id measuring it whole
    for gpu in visible:
        _add_gpu(found, nvml, gpu, gpus_seen, measured)
    return found


@dataclass(frozen=True)
class _SeenGpu:
    """What discovery could learn about NVML device ``index``; ``error`` if it cannot be opened."""

    index: int
    handle: Any
    uuid: str | None
    name: str
    error: str | None = None


def _open_gpu(nvml: ModuleType, index: int) -> _SeenGpu:
    handle, error = nvml_call(nvml, "nvmlDeviceGetHandleByIndex", index)
    if error is not None:
        return _SeenGpu(index, None, None, f"NVIDIA GPU (NVML {index})", error)
    uuid, uuid_error = nvml_call(nvml, "nvmlDeviceGetUUID", handle)
    uuid = None if uuid_error else _text(uuid)
    name, name_error = nvml_call(nvml, "nvmlDeviceGetName", handle)
    name = f"NVIDIA GPU (name unavailable: {name_error})" if name_error else _text(name)
    identity = uuid if uuid is not None else f"UUID unavailable: {uuid_error}"
    return _SeenGpu(index, handle, uuid, f"{name} (NVML {index}, {identity})")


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
    seen: Sequence[_SeenGpu],
    measured: dict[int, str],
) -> None:
    device = f"gpu:{gpu.cuda_index}"
    extra_notes: list[str] = []
    index = gpu.nvml_index
    if index is None:  # a MIG slice: measure its physical GPU, once
        index = _mig_parent(nvml, gpu.token, [g.uuid for g in seen])
        if index is None:
            found.unavailable.append(Unavailable(device, "gpu", f"MIG slice {gpu.token}", MIG_REASON))
            return
        if index in measured:
            found.unavailable.append(
                Unavailable(device, "gpu", f"MIG slice {gpu.token} of NVML {index}",
                            f"same physical GPU as {measured[index]}, which is measured whole there "
                            "(NVML has no per-slice energy)", affects_totals=False)
            )
            return
        extra_notes.append(f"{device} is MIG slice {gpu.token} of NVML GPU {index}")
    entry = seen[index]
    if entry.error is not None:
        found.unavailable.append(
            Unavailable(device, "gpu", entry.name, f"NVML cannot open this GPU: {entry.error}",
                        fix=ACCESS_FIX)
        )
        return
    handle, name = entry.handle, entry.name
    if gpu.nvml_index is None or _mig_enabled(nvml, handle):
        extra_notes.append(MIG_NOTE)
        found.notes.append(f"{device}: {MIG_NOTE}")
    measured[index] = device
    counter_ok, counter_err = _supported(nvml, "nvmlDeviceGetTotalEnergyConsumption", handle)
    if counter_ok:
        info = SourceInfo(
            device, "gpu", Quantity.ENERGY, Reading.COUNTER, Provenance.COUNTER, name,
            "NVML total energy counter (nvmlDeviceGetTotalEnergyConsumption)", "J",
            notes=tuple(extra_notes), serial=entry.uuid,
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
            notes = [*extra_notes, f"no energy counter ({counter_err}): power readings are integrated"]
            if ampere:
                notes.append("power readings are 1 s averages on this GPU (Ampere or newer)")
            info = SourceInfo(
                device, "gpu", Quantity.ENERGY, Reading.GAUGE, Provenance.INTEGRATED, name,
                "NVML power polling (nvmlDeviceGetPowerUsage), trapezoidal integration", "W",
                update_period_s=AMPERE_POWER_AVERAGE_S if ampere else None,
                notes=tuple(notes), serial=entry.uuid,
            )
            found.sources.append(NvmlPower(nvml, handle, info))
    util_ok, util_err = _supported(nvml, "nvmlDeviceGetUtilizationRates", handle)
    if util_ok:
        info = SourceInfo(
            device, "gpu", Quantity.UTILIZATION, Reading.GAUGE, Provenance.INTEGRATED, name,
            "NVML utilisation (nvmlDeviceGetUtilizationRates), time mean", "%",
            serial=entry.uuid,
        )
        found.sources.append(NvmlUtilization(nvml, handle, info))
    else:
        found.notes.append(f"{device}: utilisation not available ({util_err})")
