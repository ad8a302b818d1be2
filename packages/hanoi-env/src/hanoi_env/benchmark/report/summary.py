"""``summary.json``: the report's figures as numbers (``docs/formats/summary.md``)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hanoi_env.benchmark.report.aggregate import Measured, group_stats
from hanoi_env.benchmark.report.load import Group
from hanoi_env.benchmark.report.stats import Estimate
from hanoi_env.benchmark.report.table2 import agent_columns, run_protocols
from hanoi_env.benchmark.results import (
    now,
)
from hanoi_env.benchmark.run.runner import TERMINATIONS

SUMMARY_FORMAT = "hanoi-bench-summary"
SUMMARY_VERSION = 1


def _est(e: Estimate, scale: float = 1.0) -> dict[str, Any]:
    s = e.scaled(scale)
    return {"value": s.value, "ci_low": s.low, "ci_high": s.high, "n": s.n}


def _measured(m: Measured, of: int) -> dict[str, Any]:
    return {**_est(m.estimate), "covers": m.covers, "of": of, "provenance": m.provenance,
            "approximate": m.approximate, "run_share": m.share, "reason": m.reason}


def _eval_s(groups: Sequence[Group]) -> float:
    """Wall seconds of the groups' run segments (else of their episodes)."""
    segs = [s for g in groups for s in g.segments]
    if segs:
        return round(sum(float(s.get("wall_time_s") or 0.0) for s in segs), 3)
    return round(sum(float(r["wall_time_s"]) for g in groups for r in g.episodes), 3)


def _aggregate(groups: Sequence[Group]) -> dict[str, Any]:
    rows = [r for g in groups for r in g.episodes]
    n, eval_s = len(rows), _eval_s(groups)
    return {"n_episodes": n, "pc_success": 100.0 * sum(bool(r["success"]) for r in rows) / n if n else None,
            "eval_s": eval_s, "eval_ep_s": eval_s / n if n else None,
            "video_paths": [r["video"] for r in rows if r.get("video")]}


def summary_doc(groups: Sequence[Group]) -> dict[str, Any]:
    """``summary.json``: per setting and agent, the Table II figures as numbers (docs/formats/summary.md).

    Shaped like ``lerobot-eval``'s ``eval_info.json``: ``per_task`` (one entry per agent and
    setting, ``task_group`` = the setting key, ``metrics`` with ``pc_success``,
    ``n_episodes``, ``eval_s``, ``eval_ep_s``, ``video_paths`` and hanoi-bench's own
    figures; ``seed_set``, ``run_label``), ``per_group`` (task group -> agent label -> the
    same metrics; the task group is the setting key, ``<key>@test`` on the test seeds), ``per_agent``
    (label -> every setting together) and ``overall`` (the single agent's, null with several).
    """
    from hanoi_env import __version__

    per_task, per_group = [], {}
    for g in groups:
        st = group_stats(g.episodes, g.segments, g.expected)
        metrics = {
            **_aggregate([g]),
            "expected_episodes": g.expected,
            "success_rate": _est(st.success),
            "avg_advancement": _est(st.advancement),
            "duration_s": {**_est(st.duration), "concurrent_episodes": st.concurrent},
            "sim_duration_s": _est(st.sim_duration),
            "steps": _est(st.steps),
            "energy_kj": _measured(st.energy_kj, st.n),
            "gpu_power_w": _measured(st.gpu_w, st.n),
            "cpu_power_w": _measured(st.cpu_w, st.n),
            "total_power_w": _measured(st.total_w, st.n),
            "terminations": {t: st.terminations.get(t, 0) for t in TERMINATIONS},
        }
        per_task.append({"task_group": g.task_group, "agent": g.label, "agent_name": g.agent,
                         "run_label": g.run_label, "privileged": g.privileged, "setting": g.setting,
                         "seed_set": g.seed_set, "results_files": [str(f.path) for f in g.files],
                         "provenance_note": g.provenance_note(), "metrics": metrics})
        per_group.setdefault(g.task_group, {})[g.label] = metrics
    agents = agent_columns(groups)
    per_agent = {a: _aggregate([g for g in groups if g.label == a]) for a in agents}
    protocols = run_protocols(groups)
    return {"format": SUMMARY_FORMAT, "version": SUMMARY_VERSION, "hanoi_env_version": __version__,
            "created_at": now(), "protocol": protocols[0] if protocols else None,
            "per_task": per_task, "per_group": per_group, "per_agent": per_agent,
            "overall": per_agent[agents[0]] if len(agents) == 1 else None}


def write_summary(groups: Sequence[Group], path: Path | str) -> Path:
    """Write :func:`summary_doc` of ``groups`` to ``path`` (JSON, no NaN)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summary_doc(groups), indent=1, allow_nan=False) + "\n")
    return path
