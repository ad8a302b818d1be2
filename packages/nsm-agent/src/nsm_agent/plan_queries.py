"""The NSM's symbolic planner on a VLM query set: one PDDL plan per query, for Table III.

``nsm-agent plan-queries --queries DIR --out plans.jsonl`` reads the folder's
``manifest.json`` (written by ``hanoi-bench plan-queries``; docs/formats/plan_queries.md),
grounds each query's initial and goal configuration with the model's learned domain (the
blocks' boxes stacked on the model's areas, sizes from the manifest's palette, as the
agent grounds a goal), plans with the installed planner and writes one plans row per
query with ``plan_format: pddl`` and the planner's time as ``latency_s``. ``hanoi-bench
plans`` converts the PDDL plans to commands and classifies them. The images are not read:
this is the planner alone, given the true configurations (the NSM's perception is
evaluated in the episodes). nsm-agent reads the files; it never imports hanoi-env.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from nsm_agent.symbolic.grounding import GroundingError
from nsm_agent.world import configuration_poses

__all__ = ["plan_query_set"]

QUERIES_FORMAT = "hanoi-plan-queries"


def _manifest(directory: Path) -> dict[str, Any]:
    path = directory / "manifest.json"
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such file (write the query set with `hanoi-bench plan-queries "
                                f"--out {directory}`)") from None
    except json.JSONDecodeError as err:
        raise GroundingError(f"{path}: not JSON ({err})") from err
    if not isinstance(doc, dict) or doc.get("format") != QUERIES_FORMAT or doc.get("version") != 1:
        raise GroundingError(f"{path}: not a {QUERIES_FORMAT} version 1 manifest")
    return doc


def plan_query_set(queries: Path | str, out: Path | str, *, model: Path | str | None = None, planner: str = "auto",
                   search: str | None = None, timeout: float = 60.0, name: str = "nsm") -> int:
    """Write one PDDL-plan row per query of ``queries`` to ``out`` (replaced); returns the row count."""
    from nsm_agent.model import read_manifest, resolve_model_dir
    from nsm_agent.symbolic.learned_domain import LearnedDomain

    directory = Path(queries)
    doc = _manifest(directory)
    model_dir = resolve_model_dir(model)
    read_manifest(model_dir)
    domain = LearnedDomain.load(model_dir / "domain")
    areas = json.loads((model_dir / "areas.json").read_text())
    half: Mapping[int, float] = {int(p["id"]): float(p["half_size"]) for p in doc.get("palette", [])}
    rows = []
    for n, q in enumerate(doc.get("queries") or []):
        if not (isinstance(q, dict) and isinstance(q.get("id"), str) and isinstance(q.get("initial"), dict)
                and isinstance(q.get("goal"), dict)):
            raise GroundingError(f"{directory / 'manifest.json'}: query {n} needs an 'id' and 'initial' and 'goal' "
                                 "configurations (area -> block ids)")
        missing = sorted({int(b) for s in (*q["initial"].values(), *q["goal"].values()) for b in s} - set(half))
        if missing:
            raise GroundingError(f"query {q.get('id')!r}: the manifest's palette has no size for block(s) {missing}")
        problem = domain.problem_from_poses(configuration_poses(q["initial"], half, areas),
                                            configuration_poses(q["goal"], half, areas), name="query")
        result = domain.plan(problem, planner=planner, search=search, timeout=timeout)
        rows.append({"planner": name, "id": q["id"], "initial": q["initial"], "goal": q["goal"],
                     "plan": "\n".join(str(s) for s in result.steps), "plan_format": "pddl",
                     "latency_s": round(result.seconds, 6), "group": q.get("group"),
                     "optimal_moves": q.get("optimal_moves"), "query_set": str(directory),
                     "backend": {"backend": "nsm", "model": str(model_dir), "planner": result.planner,
                                 "search": result.search, "optimal": result.optimal}})
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text("".join(json.dumps(r) + "\n" for r in rows))
    return len(rows)
