"""The figures of one group: rates and means with 95 % intervals, energy by provenance."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from hanoi_env.benchmark.report.stats import Estimate, mean_ci, rate_ci
from hanoi_env.spec import CONTROL_FREQ

_STRONGEST_FIRST = ["counter", "integrated", "estimated", "unavailable"]  # strongest first
PROVENANCE_TAG = {"counter": "", "integrated": " (int.)", "estimated": " (est.)"}


@dataclass
class Measured:
    """A mean with its interval and where the numbers came from."""

    estimate: Estimate
    provenance: str | None = None  # weakest provenance of the parts, None when unavailable
    approximate: bool = False
    share: bool = False  # a per-episode share of a concurrent segment's energy
    reason: str | None = None  # why unavailable (or, for a partial figure, why the other episodes lack it)

    @property
    def covers(self) -> int:
        """Episodes the figure is computed over (``estimate.n``)."""
        return self.estimate.n


def _weakest(provs: Iterable[str]) -> str:
    return max(provs, key=lambda p: _STRONGEST_FIRST.index(p) if p in _STRONGEST_FIRST else 3)


def _episode_figure(rows: Sequence[Mapping[str, Any]], key: str, scale: float) -> Measured:
    values, provs, approx, reasons = [], [], False, []
    for r in rows:
        e = r.get("energy") or {}
        fig = e.get(key) if e.get("available") else None
        if fig and fig.get("value") is not None:
            values.append(fig["value"] * scale)
            provs.append(fig["provenance"])
            approx = approx or bool(fig.get("approximate"))
        else:
            reasons.append((fig or {}).get("note") or e.get("reason") or "not measured")
    why = "; ".join(dict.fromkeys(reasons)) or "not measured"
    if not values:
        return Measured(Estimate(None, None, None, 0), reason=why)
    return Measured(mean_ci(values, lower=0.0), _weakest(provs), approx, reason=why if reasons else None)


def _segment_share(rows: Sequence[Mapping[str, Any]], segments: Sequence[Mapping[str, Any]], key: str,
                   per_episode: bool, scale: float) -> Measured | None:
    """Energy per episode (or mean power) of concurrent segments, when episodes have none."""
    total, weight, provs = 0.0, 0.0, []
    wanted = {r["episode"] for r in rows}
    covered: set[int] = set()
    reasons: list[str] = []
    for s in segments:
        e = s.get("energy") or {}
        eps = [i for i in (s.get("episodes") or []) if i in wanted]
        fig = e.get(key) if e.get("available") else None
        if not eps:
            continue
        if not fig or fig.get("value") is None:
            reasons.append((fig or {}).get("note") or e.get("reason") or "not measured")
            continue
        if per_episode:
            total, weight = total + fig["value"], weight + len(eps)
        else:
            dur = float(e.get("duration_s") or s.get("wall_time_s") or 0.0)
            total, weight = total + fig["value"] * dur, weight + dur
        provs.append(fig["provenance"])
        covered.update(eps)
    if weight <= 0:
        return None
    if len(covered) < len(wanted):
        missing = wanted - {i for s in segments for i in (s.get("episodes") or [])}
        if missing:
            reasons.append(f"{len(missing)} episode(s) in no run segment (the run was killed before it ended)")
    why = "; ".join(dict.fromkeys(reasons)) or None
    return Measured(Estimate(total / weight * scale, None, None, len(covered)), _weakest(provs), share=True,
                    reason=why if len(covered) < len(wanted) else None)


@dataclass
class GroupStats:
    n: int
    expected: int
    success: Estimate
    advancement: Estimate
    duration: Estimate
    sim_duration: Estimate
    steps: Estimate
    energy_kj: Measured
    gpu_w: Measured
    cpu_w: Measured
    total_w: Measured
    terminations: Counter
    videos: int
    concurrency: Counter = field(default_factory=Counter)  # (mode, workers) -> episodes run with >1 worker

    @property
    def concurrent(self) -> int:
        """Episodes that ran while other episodes ran (``--workers`` > 1 or Ray)."""
        return sum(self.concurrency.values())


def episode_concurrency(row: Mapping[str, Any], segments: Sequence[Mapping[str, Any]] = ()) -> dict[str, Any] | None:
    """How an episode ran: its row's ``concurrency``, else its segment's ``mode``/``workers`` (older rows)."""
    c = row.get("concurrency")
    if isinstance(c, dict):
        return c
    for s in segments:
        if row["episode"] in (s.get("episodes") or []):
            return {"mode": s.get("mode"), "workers": s.get("workers")}
    return None


def _concurrency(rows: Sequence[Mapping[str, Any]], segments: Sequence[Mapping[str, Any]]) -> Counter:
    out: Counter = Counter()
    for r in rows:
        c = episode_concurrency(r, segments)
        if c and c.get("mode") not in (None, "serial") and (c.get("workers") is None or c["workers"] > 1):
            out[(str(c["mode"]), c.get("workers"), c.get("cpus"))] += 1
    return out


def _energy_measure(rows, segments, key: str, scale: float, per_episode: bool) -> Measured:
    m = _episode_figure(rows, key, scale)
    if m.estimate.value is None:
        share = _segment_share(rows, segments, key, per_episode, scale)
        if share is not None:
            return share
        seg_notes = [((s.get("energy") or {}).get(key) or {}).get("note") for s in segments
                     if (s.get("energy") or {}).get("available")]
        if any(seg_notes):  # the run was measured, this figure was not: say why
            m.reason = "; ".join(dict.fromkeys(n for n in seg_notes if n))
    return m


def group_stats(rows: Sequence[Mapping[str, Any]], segments: Sequence[Mapping[str, Any]] = (),
                expected: int | None = None) -> GroupStats:
    """Table II figures of a set of episode rows (segments give run-level energy shares)."""
    n = len(rows)
    return GroupStats(
        n=n,
        expected=n if expected is None else expected,
        success=rate_ci(sum(bool(r["success"]) for r in rows), n),
        advancement=mean_ci([float(r["advancement"]) for r in rows], 0.0, 1.0),
        duration=mean_ci([float(r["wall_time_s"]) for r in rows], 0.0),
        sim_duration=mean_ci([float(r.get("sim_time_s", r["steps"] / CONTROL_FREQ)) for r in rows], 0.0),
        steps=mean_ci([float(r["steps"]) for r in rows], 0.0),
        energy_kj=_energy_measure(rows, segments, "total_j", 1e-3, True),
        gpu_w=_energy_measure(rows, segments, "gpu_power_w", 1.0, False),
        cpu_w=_energy_measure(rows, segments, "cpu_power_w", 1.0, False),
        total_w=_energy_measure(rows, segments, "total_power_w", 1.0, False),
        terminations=Counter(r["termination"] for r in rows),
        videos=sum(1 for r in rows if r.get("video")),
        concurrency=_concurrency(rows, segments),
    )
