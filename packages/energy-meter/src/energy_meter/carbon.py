"""Carbon: grams of CO2-equivalent from energy and a grid carbon intensity.

The intensity is given by the user (gCO2e per kWh, e.g. from the electricity supplier or a
live grid service) or looked up by region in a table shipped with the package
(``data/grid_intensity.json``: yearly averages per country from CodeCarbon, built from
Ember and Energy Institute data via Our World in Data; see ``data/NOTICE.md``). No network
access. Every carbon figure is ``estimated`` (an average intensity, not the grid's mix at
the time of the run) and its note names the intensity and its source.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass
from importlib import resources
from typing import Any

from energy_meter.errors import ConfigError
from energy_meter.provenance import Provenance
from energy_meter.result import Figure, TotalResult

GRID_TABLE = "grid_intensity.json"
J_PER_KWH = 3.6e6


@dataclass(frozen=True)
class GridIntensity:
    """A grid carbon intensity in gCO2e/kWh and where it came from."""

    g_per_kwh: float
    source: str
    region: str | None = None

    def __post_init__(self) -> None:
        if isinstance(self.g_per_kwh, bool) or not isinstance(self.g_per_kwh, int | float) or not (
            math.isfinite(self.g_per_kwh) and self.g_per_kwh >= 0
        ):
            raise ConfigError(
                f"grid carbon intensity must be a number of gCO2e per kWh >= 0, got {self.g_per_kwh!r}"
            )

    @classmethod
    def given(cls, g_per_kwh: float) -> GridIntensity:
        """An intensity the user gave."""
        return cls(g_per_kwh, "given by the user")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"g_per_kwh": self.g_per_kwh, "source": self.source, "region": self.region}


@functools.cache
def _table() -> dict[str, Any]:
    return json.loads(resources.files("energy_meter").joinpath("data", GRID_TABLE).read_text())


def regions() -> dict[str, dict[str, Any]]:
    """The shipped table: ISO 3166-1 alpha-3 code -> ``{"country", "g_per_kwh", "year"}``."""
    return dict(_table()["regions"])


def region_intensity(code: str) -> GridIntensity:
    """The shipped yearly intensity of region ``code`` (ISO 3166-1 alpha-3, e.g. ``FRA``)."""
    table = _table()
    entry = table["regions"].get(str(code).upper())
    if entry is None:
        sample = "FRA, DEU, USA, GBR, IND, CHN"
        raise ConfigError(
            f"unknown region {code!r}: use an ISO 3166-1 alpha-3 country code such as {sample} "
            f"({len(table['regions'])} in the shipped table; `energy-meter regions` lists them), "
            "or give the intensity in gCO2e/kWh"
        )
    return GridIntensity(
        float(entry["g_per_kwh"]),
        f"{entry['country']} {entry['year']} yearly average, {table['source']}",
        str(code).upper(),
    )


def emissions(energy: Figure, intensity: GridIntensity) -> Figure:
    """``energy`` (J) x ``intensity`` as gCO2e; unavailable if the energy is."""
    if energy.value is None:
        return Figure.unavailable("gCO2e", energy.note or "energy unavailable")
    note = (
        f"{energy.provenance.value} energy x {intensity.g_per_kwh:g} gCO2e/kWh "
        f"({intensity.source})"
    )
    return Figure(energy.value / J_PER_KWH * intensity.g_per_kwh, "gCO2e", Provenance.ESTIMATED,
                  energy.approximate, note)


def carbon_document(total: TotalResult, intensity: GridIntensity) -> dict[str, Any]:
    """The ``carbon`` part of a run document: the intensity, and gross and net emissions."""
    return {
        "intensity": intensity.to_dict(),
        "gross_gco2e": emissions(total.energy_j, intensity).to_dict(),
        "net_gco2e": emissions(total.net_energy_j, intensity).to_dict(),
    }
