"""Ask a planner backend for a plan per query and write the rows ``hanoi-bench plans`` reads.

One JSON line per query, appended and flushed as soon as the answer is in (an
interrupted run keeps its answers; the next run with the same ``--out`` skips the query
ids this planner already has, and with ``retry_errors`` asks again those that got no
answer). Row fields (docs/formats/plans.md): ``planner``, ``id``, ``initial``, ``goal``,
``plan`` (the answer's text, "" when there is none), ``plan_format`` (``commands``),
``latency_s`` (the answered request, or the local generation; null without an answer),
``wall_s`` (the whole query, retries and waits included), ``prompt_version`` and
``prompt`` (the text sent), ``backend`` (what answered), ``attempts``, ``answer`` (the
backend's metadata: finish reason, usage, token counts), ``error`` and ``error_kind``
(null, or why there is no usable answer: then ``hanoi-bench plans`` calls it
unparseable), ``energy`` (local models, when measured: the energy-meter window document
of the query), and the query's ``group``, ``optimal_moves`` and ``query_set``.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Protocol

from vla_agent.planners.energy import QueryMeter
from vla_agent.planners.errors import AnswerError, PlannerError
from vla_agent.planners.openai_chat import Answer
from vla_agent.planners.prompt import PROMPT_VERSION, build_prompt
from vla_agent.planners.queries import QuerySet

__all__ = ["PlanBackend", "RunSummary", "plan_queries", "read_rows"]


class PlanBackend(Protocol):
    local: bool

    def describe(self) -> dict[str, Any]: ...

    def generate(self, prompt: str, images: Sequence[Path]) -> Answer: ...


@dataclass
class RunSummary:
    out: Path
    total: int  # queries in the set
    new: int = 0
    skipped: int = 0
    errors: int = 0
    first_error: str | None = None
    error_kinds: dict[str, int] = field(default_factory=dict)


def _bar(items: Sequence[Any], desc: str, progress: bool):
    """A tqdm bar when tqdm is installed (it is not a vla-agent dependency), else the items."""
    if progress:
        try:
            from tqdm import tqdm
        except ImportError:
            return items
        return tqdm(items, desc=desc, unit="query")
    return items


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of an existing plans file (:class:`PlannerError` naming a malformed line)."""
    rows = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as err:
            raise PlannerError(
                f"{path}:{n}: not valid JSON ({err.msg}); fix or remove the line, or give another --out"
            ) from None
        if not isinstance(row, dict):
            raise PlannerError(f"{path}:{n}: expected a JSON object")
        rows.append(row)
    return rows


def _existing(out: Path, planner: str, prompt_version: str, retry_errors: bool) -> tuple[set[str], list[dict] | None]:
    """The ids this planner has answered, and the rows to rewrite ``out`` with (None: keep it as it is)."""
    if not out.exists():
        return set(), None
    if not out.is_file():
        raise PlannerError(f"--out {out} is not a file")
    rows = read_rows(out)
    mine = [r for r in rows if r.get("planner") == planner]
    other = sorted({str(r.get("prompt_version")) for r in mine} - {prompt_version})
    if other:
        raise PlannerError(f"{out} holds answers of planner {planner!r} to prompt {other[0]!r},"
                           f" not {prompt_version!r}; give another --planner name or --out")
    keep = [r for r in rows if not (retry_errors and r.get("planner") == planner and r.get("error"))]
    done = {str(r.get("id")) for r in keep if r.get("planner") == planner}
    return done, (keep if len(keep) != len(rows) else None)


def plan_queries(queries: QuerySet, backend: PlanBackend, out: Path | str, *, planner: str,
                 prompt_version: str = PROMPT_VERSION, meter: QueryMeter | None = None, retry_errors: bool = False,
                 limit: int | None = None, progress: bool = True) -> RunSummary:
    """Query ``backend`` for every query of ``queries`` not yet in ``out`` (see the module docstring)."""
    if not planner.strip():
        raise PlannerError("the planner name must be a non-empty string")
    out = Path(out)
    done, rewrite = _existing(out, planner, prompt_version, retry_errors)
    if rewrite is not None:  # --retry-errors: drop this planner's error rows (all of them, maybe): asked again
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text("".join(json.dumps(r) + "\n" for r in rewrite))
        os.replace(tmp, out)
    todo = [q for q in queries.queries if q.id not in done]
    summary = RunSummary(out, len(queries), skipped=len(queries) - len(todo))
    if limit is not None:
        todo = todo[:limit]
    out.parent.mkdir(parents=True, exist_ok=True)
    described = backend.describe()
    with open(out, "a") as f:
        for q in _bar(todo, f"{planner}: {len(todo)} queries", progress):
            prompt = build_prompt(q.blocks, prompt_version, queries.colours)
            row: dict[str, Any] = {
                "planner": planner, "id": q.id, "initial": q.initial, "goal": q.goal, "plan": "",
                "plan_format": "commands", "latency_s": None, "wall_s": None, "prompt_version": prompt_version,
                "prompt": prompt, "backend": described, "attempts": 0, "answer": None, "error": None,
                "error_kind": None, "group": q.group, "optimal_moves": q.optimal_moves,
                "query_set": str(queries.directory), "created_at": datetime.now(UTC).isoformat(timespec="seconds"),
            }
            t0 = time.perf_counter()
            if meter is not None:
                meter.begin(q.id)
            try:
                answer = backend.generate(prompt, [q.initial_image, q.goal_image])
                row.update(plan=answer.text, latency_s=round(answer.latency_s, 6), attempts=answer.attempts,
                           answer=answer.meta)
            except AnswerError as err:
                row.update(error=str(err), error_kind=err.kind, attempts=err.attempts,
                           latency_s=None if err.latency_s is None else round(err.latency_s, 6))
                summary.errors += 1
                summary.first_error = summary.first_error or f"{q.id}: {err}"
                summary.error_kinds[err.kind] = summary.error_kinds.get(err.kind, 0) + 1
            except BaseException:
                if meter is not None:
                    meter.discard(q.id)
                raise
            if meter is not None:
                row["energy"] = meter.end(q.id)
            row["wall_s"] = round(time.perf_counter() - t0, 6)
            f.write(json.dumps(row) + "\n")
            f.flush()
            summary.new += 1
    return summary
