"""The results row of one episode (its fields: :mod:`hanoi_env.benchmark.results`)."""

from __future__ import annotations

import json
import os
import socket
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hanoi_env.benchmark.settings import EpisodeSpec
from hanoi_env.spec import CONTROL_FREQ

if TYPE_CHECKING:
    from hanoi_env.benchmark.run.episode import EpisodeOutcome

__all__ = ["agent_record", "episode_row"]


def episode_row(spec: EpisodeSpec, outcome: EpisodeOutcome, agent: Any, *, video_path: Path | None = None,
                energy: dict[str, Any] | None = None) -> dict[str, Any]:
    """The row of ``outcome`` (``energy`` only when measured; ``agent_record`` when the agent keeps one)."""
    info = outcome.step_info
    completed = int(info.get("subtasks_completed", 0))
    subtasks_total = 2 * spec.optimal_moves
    row: dict[str, Any] = {
        "type": "episode",
        "episode": spec.index,
        "seed": spec.seed,
        "initial": spec.initial,
        "goal": spec.goal,
        "start": outcome.start,
        "optimal_moves": spec.optimal_moves,
        "success": bool(info.get("success", False)) and outcome.termination == "success",
        "subtasks_completed": completed,
        "subtasks_total": subtasks_total,
        "advancement": completed / subtasks_total if subtasks_total else 1.0,
        "termination": outcome.termination,
        "violation": info.get("violation"),
        "error": outcome.error,
        "steps": outcome.steps,
        "sim_time_s": outcome.steps / CONTROL_FREQ,
        "wall_time_s": round(outcome.wall_time_s, 4),
        "agent_time_s": round(outcome.agent_time_s, 4),
        "final_state": info.get("symbolic_state", spec.initial),
        "video": str(video_path) if video_path is not None else None,
        "worker": f"{socket.gethostname()}:{os.getpid()}",
        "finished_at": datetime.now(UTC).isoformat(timespec="seconds"),
    }
    if outcome.commands is not None:
        row["commands"] = outcome.commands
    record = agent_record(agent)
    if record is not None:
        row["agent_record"] = record
    if energy is not None:
        row["energy"] = energy
    return row


def agent_record(agent: Any) -> Any:
    """The agent's ``episode_record()`` (plans, replans, ...) if it has one and it is JSON."""
    fn = getattr(agent, "episode_record", None)
    if not callable(fn):
        return None
    try:
        record = fn()
        json.dumps(record)
    except Exception as err:  # a broken record must not lose the episode
        return {"error": f"episode_record() failed: {type(err).__name__}: {err}"}
    return record
