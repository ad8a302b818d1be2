"""What an agent's own rules did: the mean count of each event it records, per run.

An agent whose ``episode_record()`` holds ``events``, a list of ``{"event": KIND, ...}``
(the NSM agent's recoveries, stall hand-overs, grasp searches, ...), gets one row per agent,
run label, setting and seed set: episodes, success and advancement, and the mean count of
each event kind per episode. Runs of one agent under several configurations, told apart
by ``hanoi-bench run --label``, make the rows of an ablation table.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["event_counts", "supervision_markdown"]


def event_counts(row: Mapping[str, Any]) -> Counter | None:
    """The event kinds of one episode row and their counts; None when its agent records no events."""
    record = row.get("agent_record")
    events = record.get("events") if isinstance(record, Mapping) else None
    if not isinstance(events, list):
        return None
    return Counter(str(e.get("event")) for e in events if isinstance(e, Mapping))


def supervision_markdown(groups: Sequence[Any]) -> tuple[str, list[dict[str, Any]]]:
    """The table (markdown, empty when no group's agent records events) and its CSV records."""
    rows = []
    for g in groups:
        counts = [c for c in (event_counts(r) for r in g.episodes) if c is not None]
        if counts and len(counts) == len(g.episodes):
            rows.append((g, counts))
    if not rows:
        return "", []
    kinds = sorted({k for _, counts in rows for c in counts for k in c})
    head = "| Agent | Setting | Seeds | Episodes | Success (%) | Advancement (%) | " + \
        " | ".join(kinds) + " |"
    lines = ["**What the agent's rules did** (mean events per episode)", "", head,
             "|---|---|---|---:|---:|---:|" + "---:|" * len(kinds)]
    records = []
    for g, counts in rows:
        n = len(g.episodes)
        success = 100.0 * sum(bool(r["success"]) for r in g.episodes) / n
        advancement = 100.0 * sum(float(r["advancement"]) for r in g.episodes) / n
        means = {k: sum(c.get(k, 0) for c in counts) / n for k in kinds}
        episodes = f"{n}" if n >= g.expected else f"{n} of {g.expected}"
        lines.append(f"| {g.label} | {g.key} | {g.seed_set} | {episodes} | {success:.1f} | {advancement:.1f} | "
                     + " | ".join(f"{means[k]:.2f}" for k in kinds) + " |")
        records.append({"agent": g.label, "setting": g.key, "seed_set": g.seed_set, "episodes": n,
                        "expected": g.expected, "success_pct": round(success, 2),
                        "advancement_pct": round(advancement, 2), **{f"events_{k}": round(means[k], 4) for k in kinds}})
    return "\n".join(lines) + "\n", records
