"""Read a query folder written by ``hanoi-bench plan-queries`` (docs/formats/plan_queries.md).

vla-agent reads the folder's files only (it never imports hanoi-env): ``manifest.json``
(format ``hanoi-plan-queries``, version 1) lists each query's id, blocks, initial and goal
configurations and its two images, relative to the folder. :func:`load_queries` checks
the whole folder before the first query is sent: a missing manifest, a query without an
id or a configuration, and a missing image are a :class:`QuerySetError` naming the query
and the file.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vla_agent.planners.errors import QuerySetError
from vla_agent.planners.prompt import DEFAULT_COLOURS

__all__ = ["FORMAT", "VERSION", "Query", "QuerySet", "load_queries"]

FORMAT = "hanoi-plan-queries"
VERSION = 1
MANIFEST = "manifest.json"


@dataclass(frozen=True)
class Query:
    """One query: two images and the task they show (areas -> block ids, bottom to top)."""

    id: str
    blocks: tuple[int, ...]
    initial: dict[str, list[int]]
    goal: dict[str, list[int]]
    initial_image: Path
    goal_image: Path
    optimal_moves: int | None
    group: str | None


@dataclass(frozen=True)
class QuerySet:
    directory: Path
    manifest: dict[str, Any]
    queries: tuple[Query, ...]
    colours: tuple[str, ...]  # by block id from 1 (the manifest's palette)

    def __len__(self) -> int:
        return len(self.queries)


def _stacks(value: Any, where: str, field: str) -> dict[str, list[int]]:
    ok = isinstance(value, Mapping) and all(
        isinstance(k, str) and isinstance(v, list) and all(isinstance(b, int) and not isinstance(b, bool) for b in v)
        for k, v in value.items())
    if not ok:
        raise QuerySetError(f"{where}: {field!r} must map areas to lists of block ids, got {json.dumps(value)}")
    return {k: list(v) for k, v in value.items()}


def _colours(manifest: Mapping[str, Any], where: Path) -> tuple[str, ...]:
    palette = manifest.get("palette")
    if palette is None:
        return DEFAULT_COLOURS
    try:
        by_id = {int(p["id"]): str(p["colour"]) for p in palette}
    except (TypeError, KeyError, ValueError) as err:
        raise QuerySetError(f"{where}: 'palette' must be a list of {{id, colour}} objects ({err})") from None
    if sorted(by_id) != list(range(1, len(by_id) + 1)):
        raise QuerySetError(f"{where}: the palette's ids must be 1..N, got {sorted(by_id)}")
    return tuple(by_id[i] for i in range(1, len(by_id) + 1))


def load_queries(directory: Path | str) -> QuerySet:
    """The query set in ``directory`` (every image checked to exist; see the module docstring)."""
    directory = Path(directory)
    path = directory / MANIFEST
    if not directory.is_dir():
        raise QuerySetError(f"query folder {directory} does not exist (write one with `hanoi-bench plan-queries "
                            f"--out {directory}`)")
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise QuerySetError(f"{path} is missing: {directory} is not a query folder (write one with "
                            f"`hanoi-bench plan-queries --out {directory}`)") from None
    except (OSError, json.JSONDecodeError) as err:
        raise QuerySetError(f"cannot read {path}: {err}") from err
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        found = manifest.get("format") if isinstance(manifest, dict) else None
        raise QuerySetError(f"{path}: not a {FORMAT} manifest (format {found!r})")
    if manifest.get("version") != VERSION:
        raise QuerySetError(
            f"{path}: format version {manifest.get('version')!r}; this vla-agent reads version {VERSION}"
        )
    items = manifest.get("queries")
    if not isinstance(items, list) or not items:
        raise QuerySetError(f"{path}: 'queries' must be a non-empty list")
    colours = _colours(manifest, path)
    queries, seen, missing = [], set(), []
    for n, q in enumerate(items):
        where = f"{path}: query {n}"
        if not isinstance(q, dict) or not isinstance(q.get("id"), str) or not q["id"]:
            raise QuerySetError(f"{where}: needs a non-empty string 'id'")
        qid = q["id"]
        where = f"{path}: query {qid!r}"
        if qid in seen:
            raise QuerySetError(f"{where}: the id appears twice")
        seen.add(qid)
        initial, goal = _stacks(q.get("initial"), where, "initial"), _stacks(q.get("goal"), where, "goal")
        blocks = tuple(sorted(b for s in initial.values() for b in s))
        if not blocks or blocks != tuple(sorted(b for s in goal.values() for b in s)):
            raise QuerySetError(f"{where}: initial and goal must hold the same blocks, got {initial} and {goal}")
        if blocks[0] < 1 or blocks[-1] > len(colours):
            raise QuerySetError(f"{where}: block ids must be 1..{len(colours)} (the palette), got {list(blocks)}")
        images = []
        for key in ("initial_image", "goal_image"):
            rel = q.get(key)
            if not isinstance(rel, str) or not rel:
                raise QuerySetError(f"{where}: needs {key!r} (a path relative to {directory})")
            image = directory / rel
            if not image.is_file():
                missing.append(f"query {qid!r}: {key.replace('_', ' ')} {image}")
            images.append(image)
        moves = q.get("optimal_moves")
        queries.append(Query(qid, blocks, initial, goal, images[0], images[1],
                             int(moves) if isinstance(moves, int) else None, q.get("group")))
    if missing:
        more = f" (and {len(missing) - 3} more)" if len(missing) > 3 else ""
        raise QuerySetError(f"{directory}: missing image(s): {'; '.join(missing[:3])}{more}. If `hanoi-bench "
                            f"plan-queries --out {directory}` was interrupted, run it again to finish the set")
    return QuerySet(directory, manifest, tuple(queries), colours)
