"""CPU package and DRAM energy from the RAPL powercap tree in sysfs (Intel and AMD).

Zones overlap: ``psys`` (platform) contains the packages and ``core``/``uncore`` sit inside
their package, so only package zones and ``dram`` zones (not part of the package domain)
are used. A package zone is ``package-N`` (one per socket, device ``cpu:N``) or, when the
kernel sees several dies in a package, ``package-N-die-M`` (device ``cpu:N-die-M``). Some
kernels (AMD) create one die zone per die that all read the same package counter: die zones
of one package whose counters read the same value are measured once, as ``cpu:N``. Zones
come from three interfaces: ``intel-rapl`` (MSR), ``intel-rapl-tpmi`` (TPMI, newer Xeons)
and ``intel-rapl-mmio``; where two of them expose the same package, the first in that order
is used and the others are skipped. Counters wrap at ``max_energy_range_uj``; the sampler
reads each counter at least twice per shortest wrap period (range / :data:`ASSUMED_MAX_POWER_W`).
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from energy_meter.errors import CounterDiscontinuity, SourceReadError
from energy_meter.provenance import Provenance
from energy_meter.sources.base import Discovery, Quantity, Reading, Source, SourceInfo, Unavailable

DEFAULT_ROOT = Path("/sys/class/powercap")
#: Upper bound on one zone's power, used to turn the counter range into a wrap period.
ASSUMED_MAX_POWER_W = 1000.0
#: RAPL counters update about every millisecond (Intel SDM, vol. 3B, 15.10).
RAPL_UPDATE_PERIOD_S = 0.001
PERMISSION_REASON = (
    "RAPL energy counters are readable by root only (kernel fix for CVE-2020-8694, "
    "Platypus power side channel)"
)

_ZONE_DIR = re.compile(r"^(intel-rapl|intel-rapl-tpmi|intel-rapl-mmio):(\d+(?::\d+)*)$")
_PACKAGE = re.compile(r"package-(\d+)(?:-die-(\d+))?")
#: Preference among interfaces exposing the same zone (lower first).
INTERFACE_ORDER = {"intel-rapl": 0, "intel-rapl-tpmi": 1, "intel-rapl-mmio": 2}

TextReader = Callable[[Path], str]


def _read_text(path: Path) -> str:
    return path.read_text()


@dataclass(frozen=True)
class RaplZone:
    """One zone directory of the powercap tree."""

    path: Path
    interface: str  # "intel-rapl" (MSR), "intel-rapl-tpmi" or "intel-rapl-mmio"
    numbers: tuple[int, ...]  # (0,) for intel-rapl:0, (0, 2) for intel-rapl:0:2
    name: str  # contents of the ``name`` file: package-0, dram, core, uncore, psys

    @property
    def zone_id(self) -> str:
        """The directory name, e.g. ``intel-rapl:0:2``."""
        return self.path.name


def scan_zones(root: Path, read: TextReader = _read_text) -> list[RaplZone]:
    """All RAPL zones under ``root`` (flat, as in /sys/class/powercap), sorted by id."""
    zones = []
    if not root.is_dir():
        return zones
    for entry in sorted(root.iterdir()):
        match = _ZONE_DIR.match(entry.name)
        if match is None or not entry.is_dir():
            continue
        try:
            name = read(entry / "name").strip()
        except OSError:
            name = "unknown"
        numbers = tuple(int(n) for n in match.group(2).split(":"))
        zones.append(RaplZone(entry, match.group(1), numbers, name))
    return zones


class RaplCounter(Source):
    """The ``energy_uj`` counter of one zone, unwrapped into cumulative joules."""

    def __init__(
        self,
        zone: RaplZone,
        device: str,
        kind: str,
        max_range_uj: int | None,
        read: TextReader = _read_text,
    ) -> None:
        self.zone = zone
        self.max_range_uj = max_range_uj
        self._read = read
        self._path = zone.path / "energy_uj"
        self._last_raw: int | None = None
        self._total_uj = 0
        notes: list[str] = []
        wrap_period = None
        if max_range_uj is None:
            notes.append(
                f"{zone.zone_id}/max_energy_range_uj is missing: wrap-around cannot be "
                "corrected, windows spanning a wrap are reported unavailable"
            )
        else:
            wrap_period = max_range_uj * 1e-6 / ASSUMED_MAX_POWER_W
        label = "DRAM" if kind == "dram" else "package"
        self.info = SourceInfo(
            device=device,
            kind=kind,
            quantity=Quantity.ENERGY,
            reading=Reading.COUNTER,
            provenance=Provenance.COUNTER,
            name=f"RAPL {zone.name} ({zone.zone_id})",
            method=f"RAPL {label} energy counter {self._path}",
            unit="J",
            update_period_s=RAPL_UPDATE_PERIOD_S,
            wrap_period_s=wrap_period,
            notes=tuple(notes),
        )

    def _raw(self) -> int:
        try:
            return int(self._read(self._path).strip())
        except PermissionError as err:
            raise SourceReadError(f"{self._path}: permission denied ({PERMISSION_REASON})") from err
        except (OSError, ValueError) as err:
            raise SourceReadError(f"{self._path}: {err}") from err

    def read(self) -> float:
        """Cumulative energy in J since the first read, corrected for wrap-around."""
        raw = self._raw()
        if self._last_raw is None:
            self._last_raw = raw
            return 0.0
        delta = raw - self._last_raw
        self._last_raw = raw
        if delta < 0:
            if self.max_range_uj is None:
                raise CounterDiscontinuity(
                    f"{self._path} went backwards ({raw - delta} -> {raw} uJ) and "
                    "max_energy_range_uj is missing, so the wrap cannot be corrected",
                    self._total_uj * 1e-6,
                )
            delta += self.max_range_uj
            if delta < 0:
                raise CounterDiscontinuity(
                    f"{self._path} went backwards by more than max_energy_range_uj",
                    self._total_uj * 1e-6,
                )
        self._total_uj += delta
        return self._total_uj * 1e-6


def _max_range(zone: RaplZone, read: TextReader) -> int | None:
    try:
        value = int(read(zone.path / "max_energy_range_uj").strip())
    except (OSError, ValueError):
        return None
    return value if value > 0 else None


def _permission_fix(paths: list[Path]) -> str:
    return (
        f"run as root, or make the counters readable (until the next reboot): "
        f"sudo chmod a+r {' '.join(str(p) for p in paths)}"
    )


def discover_rapl(root: Path | str = DEFAULT_ROOT, read: TextReader = _read_text) -> Discovery:
    """Package zones per socket and DRAM zones under ``root``, each checked readable.

    ``read`` reads one sysfs file; tests pass a fake to simulate a non-root user.
    """
    root = Path(root)
    found = Discovery()
    zones = scan_zones(root, read)
    if not zones:
        found.unavailable.append(
            Unavailable(
                device="cpu",
                kind="cpu",
                name="RAPL",
                reason=f"no RAPL zones under {root} (no intel_rapl/powercap driver: "
                "typical of VMs and containers)",
                fix="on bare metal: sudo modprobe intel_rapl_msr (Intel and AMD)",
            )
        )
        return found

    chosen: dict[str, tuple[RaplZone, str]] = {}  # device id -> zone, kind
    parent_suffix: dict[tuple[str, int], str] = {}  # (interface, zone number) -> "0" or "0-die-1"
    for zone in (z for z in zones if len(z.numbers) == 1):
        package = _PACKAGE.fullmatch(zone.name)
        if package:
            socket, die = package.groups()
            suffix = socket if die is None else f"{socket}-die-{die}"
            parent_suffix[(zone.interface, zone.numbers[0])] = suffix
            device = f"cpu:{suffix}"
        elif zone.name == "dram":
            device = f"dram:{zone.numbers[0]}"
        else:
            found.notes.append(
                f"skipped {zone.zone_id} ({zone.name}): overlaps the package zones"
                if zone.name == "psys"
                else f"skipped {zone.zone_id} ({zone.name}): not a package or DRAM zone"
            )
            continue
        _choose(found, chosen, zone, device, "cpu" if package else "dram")
    for zone in (z for z in zones if len(z.numbers) > 1):
        if zone.name != "dram":
            found.notes.append(
                f"skipped {zone.zone_id} ({zone.name}): contained in its package zone"
            )
            continue
        suffix = parent_suffix.get((zone.interface, zone.numbers[0]), str(zone.numbers[0]))
        _choose(found, chosen, zone, f"dram:{suffix}", "dram")
    _merge_shared_die_counters(found, chosen, read)

    denied: list[tuple[str, RaplZone]] = []
    for device, (zone, kind) in sorted(chosen.items()):
        counter = RaplCounter(zone, device, kind, _max_range(zone, read), read)
        try:
            counter.read()
        except SourceReadError as err:
            if isinstance(err.__cause__, PermissionError):
                denied.append((device, zone))
            else:
                found.unavailable.append(Unavailable(device, kind, counter.info.name, str(err)))
            continue
        found.sources.append(counter)
    if denied:
        fix = _permission_fix([zone.path / "energy_uj" for _, zone in denied])
        for device, zone in denied:
            kind = "dram" if device.startswith("dram") else "cpu"
            found.unavailable.append(
                Unavailable(
                    device,
                    kind,
                    f"RAPL {zone.name} ({zone.zone_id})",
                    f"{zone.path / 'energy_uj'}: permission denied. {PERMISSION_REASON}",
                    fix,
                )
            )
    return found


def _choose(
    found: Discovery,
    chosen: dict[str, tuple[RaplZone, str]],
    zone: RaplZone,
    device: str,
    kind: str,
) -> None:
    """Keep one zone per device, preferring MSR over TPMI over MMIO duplicates."""
    previous = chosen.get(device)
    if previous is None:
        chosen[device] = (zone, kind)
        return
    rank = INTERFACE_ORDER.__getitem__
    keep, drop = (
        (previous[0], zone) if rank(previous[0].interface) <= rank(zone.interface) else (zone, previous[0])
    )
    chosen[device] = (keep, kind)
    found.notes.append(
        f"skipped {drop.zone_id} ({drop.name}): same counter as {keep.zone_id}, not summed twice"
    )


def _raw_or_none(zone: RaplZone, read: TextReader) -> int | None:
    try:
        return int(read(zone.path / "energy_uj").strip())
    except (OSError, ValueError):
        return None


#: Two die zones whose counters, read back to back, differ by less than this are one counter.
SHARED_COUNTER_TOLERANCE_UJ = 1_000_000


def _merge_shared_die_counters(
    found: Discovery, chosen: dict[str, tuple[RaplZone, str]], read: TextReader
) -> None:
    """Measure once the die zones of a package that all read one package counter.

    Some kernels (AMD) create a ``package-N-die-M`` zone per die, each reading the same
    per-package counter. Read the dies back to back and the first again: one shared
    counter reads non-decreasing values within a moment's energy of each other, separate
    counters (Intel multi-die packages) read unrelated totals.
    """
    groups: dict[tuple[str, str], list[str]] = {}
    for device in chosen:
        prefix, _, suffix = device.partition(":")
        if "-die-" in suffix:
            groups.setdefault((prefix, suffix.split("-die-")[0]), []).append(device)
    for (prefix, socket), devices in sorted(groups.items()):
        if len(devices) < 2:
            continue
        devices.sort(key=lambda d: int(d.rsplit("-die-", 1)[1]))
        zones = [chosen[d][0] for d in devices]
        values = [_raw_or_none(z, read) for z in zones]
        again = _raw_or_none(zones[0], read)
        if None in values or again is None:
            continue
        sequence = [*values, again]
        shared = all(b >= a for a, b in itertools.pairwise(sequence)) and (
            again - values[0] < SHARED_COUNTER_TOLERANCE_UJ
        )
        if not shared:
            continue
        keep_zone, kind = chosen.pop(devices[0])
        for device in devices[1:]:
            dropped = chosen.pop(device)[0]
            found.notes.append(
                f"skipped {dropped.zone_id} ({dropped.name}): reads the same package counter "
                f"as {keep_zone.zone_id} ({keep_zone.name}), measured once as {prefix}:{socket}"
            )
        chosen[f"{prefix}:{socket}"] = (keep_zone, kind)
