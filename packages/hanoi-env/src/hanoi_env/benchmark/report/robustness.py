"""The robustness table: what each agent loses under each perturbation.

A perturbed setting (``hanoi3-camera``, ...; :mod:`hanoi_env.benchmark.settings`) plays its
base setting's episodes, so each row compares an agent's perturbed episodes with its own
unperturbed ones *on the same episodes* (index, seed, start, blocks): success and
advancement under the perturbation, on the base, and the drop in percentage points. A
perturbed group without its base (same agent label, start and seed set) still gets a row,
with the base columns empty.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from hanoi_env.benchmark.settings import setting_key

__all__ = ["robustness_markdown"]


def _rates(rows: Sequence[dict[str, Any]]) -> tuple[float, float]:
    n = len(rows)
    return (100.0 * sum(bool(r["success"]) for r in rows) / n, 100.0 * sum(float(r["advancement"]) for r in rows) / n)


def robustness_markdown(groups: Sequence[Any]) -> tuple[str, list[dict[str, Any]]]:
    """``("", [])`` when no group is of a perturbed setting; else the table and its records."""
    perturbed = [g for g in groups if g.setting.get("base")]
    if not perturbed:
        return "", []
    by_key = {(g.label, g.key, g.seed_set): g for g in groups}
    lines = ["**Robustness: success and advancement under each perturbation, against the same episodes "
             "unperturbed**", "",
             "| Agent | Setting | Perturbation | Seeds | Episodes | Success (%) | Unperturbed (%) | Drop (pp) "
             "| Advancement (%) | Unperturbed (%) | Drop (pp) |",
             "|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    records = []
    for g in perturbed:
        kinds = ", ".join(f"{k} x{m:g}" for k, m in (g.setting.get("perturbation") or {}).items())
        base = by_key.get((g.label, setting_key(g.setting["base"], g.setting.get("start", "tower")), g.seed_set))
        mine = {int(r["episode"]): r for r in g.episodes}
        theirs = {int(r["episode"]): r for r in base.episodes} if base else {}
        common = sorted(set(mine) & set(theirs))
        rows = [mine[i] for i in common] if common else list(mine.values())
        success, adv = _rates(rows)
        rec = {"agent": g.label, "setting": g.key, "perturbation": kinds, "seed_set": g.seed_set,
               "episodes": len(rows), "success_pct": success, "advancement_pct": adv,
               "base_success_pct": None, "base_advancement_pct": None}
        cells = ["", "", "", ""]
        if common:
            b_success, b_adv = _rates([theirs[i] for i in common])
            rec.update(base_success_pct=b_success, base_advancement_pct=b_adv)
            cells = [f"{b_success:.1f}", f"{b_success - success:+.1f}", f"{b_adv:.1f}", f"{b_adv - adv:+.1f}"]
        lines.append(f"| {g.label} | {g.key} | {kinds} | {g.seed_set} | {len(rows)} | {success:.1f} | {cells[0]} "
                     f"| {cells[1]} | {adv:.1f} | {cells[2]} | {cells[3]} |")
        records.append(rec)
    lines += ["", "Drop: unperturbed minus perturbed, over the episodes both runs hold (an empty cell: the agent's "
              "unperturbed run of the base setting is not among the results)."]
    return "\n".join(lines) + "\n", records
