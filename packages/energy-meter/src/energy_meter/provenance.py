"""Where a figure came from: the four provenance labels and how they combine."""

from __future__ import annotations

from collections.abc import Iterable
from enum import StrEnum


class Provenance(StrEnum):
    """How a figure was obtained, strongest first.

    - ``counter``: difference of a hardware energy counter (NVML total energy, RAPL).
    - ``integrated``: trapezoidal integral of polled power readings.
    - ``estimated``: a model (e.g. TDP x load), not a measurement.
    - ``unavailable``: could not be obtained; the figure carries the reason.
    """

    COUNTER = "counter"
    INTEGRATED = "integrated"
    ESTIMATED = "estimated"
    UNAVAILABLE = "unavailable"


_RANK = {
    Provenance.COUNTER: 0,
    Provenance.INTEGRATED: 1,
    Provenance.ESTIMATED: 2,
    Provenance.UNAVAILABLE: 3,
}


def weakest(provenances: Iterable[Provenance]) -> Provenance:
    """The weakest label among ``provenances`` (what a sum or difference of them is)."""
    labels = list(provenances)
    if not labels:
        return Provenance.UNAVAILABLE
    return max(labels, key=_RANK.__getitem__)
