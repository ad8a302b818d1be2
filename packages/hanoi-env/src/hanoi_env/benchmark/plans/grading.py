"""Planning quality (the paper's Tables III and IV): classify text plans by simulation.

A plan is text, one command per line, in the paper's formats::

    Pick the blue block.
    Place the blue block in the right area.
    Place the blue block on the red block.

:mod:`hanoi_env.benchmark.plans.parse` reads the commands, ``strict`` (the paper's
reading, the default: every non-blank line must be a command; list markers, case,
surrounding space and the final period do not matter) or ``lenient`` (also skips a
preamble, code fences and a closing sentence, and reads ``**Step 1:**`` numbering,
"onto" and similar variants). :func:`classify_plan` runs the commands on the symbolic
task from the initial configuration and calls the plan

- **unparseable** when a line is not one of the three commands (in the chosen mode);
- **invalid** when a command names a block that is not there, picks a block that is
  covered or while holding one, places a block it does not hold, places "in" an area
  that is not empty (the block would land on the top block: the command must name it),
  places on a covered or smaller block, or the plan does not end in the goal with the
  gripper empty;
- **optimal** when it reaches the goal in :func:`hanoi_env.task.optimal_distance` moves;
- **suboptimal** when it reaches the goal in more.

The paper's "invalid" is our invalid plus unparseable. A row with an ``error`` (the
planner gave no usable answer: rate limited, an HTTP error, an empty or non-text answer;
``vla-agent plan`` writes such rows) is unparseable, with the error as its reason.

## Plans file (JSONL, one query per line)

| key | meaning |
|---|---|
| ``planner`` | name of the planner (a column of the tables) |
| ``initial``, ``goal`` | configurations, area -> block ids bottom to top |
| ``plan`` | the planner's raw text (or a list of lines) |
| ``plan_format`` | optional: ``commands`` (default) or ``pddl``, a PDDL plan converted by
  :func:`hanoi_env.benchmark.plans.pddl.pddl_to_commands` before it is classified |
| ``id`` | optional query id |
| ``latency_s`` | optional: seconds the query took (Table IV) |
| ``energy`` | optional: the energy-meter window document of the query (Table IV) |
| ``error`` | optional: why the planner gave no usable answer (then unparseable); null otherwise |

Other keys (``vla-agent plan`` writes ``prompt_version``, ``prompt``, ``backend``,
``wall_s``, ...) are kept in the records and not read.

``hanoi-bench plans PLANS.jsonl [--parse strict|lenient]`` prints Table III (and Table IV
when latency or energy is present) and, with ``--out``, writes them as Markdown, LaTeX
and CSV plus ``plan_verdicts.jsonl`` (one verdict per query).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from hanoi_env.benchmark.errors import PlanFileError
from hanoi_env.benchmark.plans.parse import (
    PARSE_MODES,
    Command,
    UnparseablePlanError,
    parse_command,
    parse_plan,
)
from hanoi_env.benchmark.plans.pddl import PddlPlanError, pddl_to_commands
from hanoi_env.benchmark.report.paper import PAPER_PLAN_QUERIES, PAPER_PLANNERS, PAPER_PLANS
from hanoi_env.benchmark.report.stats import mean_ci, rate_ci
from hanoi_env.benchmark.report.tables import Table
from hanoi_env.task import (
    BLOCKS,
    Configuration,
    InvalidConfigurationError,
    optimal_distance,
    solve,
)

__all__ = [
    "PARSE_MODES",
    "PLAN_FORMATS",
    "Command",
    "PlanVerdict",
    "classify_plan",
    "cost_table",
    "load_plans",
    "optimal_plan_text",
    "parse_command",
    "parse_plan",
    "pddl_to_commands",
    "plan_tables",
    "quality_table",
    "write_plan_tables",
]

VERDICTS = ("optimal", "suboptimal", "invalid", "unparseable")
PLAN_FORMATS = ("commands", "pddl")


@dataclass(frozen=True)
class PlanVerdict:
    """``verdict`` is one of :data:`VERDICTS`; ``reason`` and ``line`` say why invalid or unparseable."""

    verdict: str
    moves: int | None  # moves executed (None when invalid or unparseable)
    optimal_moves: int
    reason: str | None = None
    line: int | None = None  # 1-based line of the plan text where it went wrong

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _colour(b: int) -> str:
    return f"{BLOCKS[b].colour} block"


def classify_plan(initial: Configuration | Mapping[str, Sequence[int]],
                  goal: Configuration | Mapping[str, Sequence[int]],
                  plan: str | Sequence[str], parse: str = "strict") -> PlanVerdict:
    """Simulate ``plan`` from ``initial``, read in ``parse`` mode; see the module docstring."""
    start, target = Configuration.coerce(initial), Configuration.coerce(goal)
    best = optimal_distance(start, target)
    try:
        commands = parse_plan(plan, parse)
    except UnparseablePlanError as err:
        return PlanVerdict("unparseable", None, best, str(err), err.line)
    stacks = {a: list(s) for a, s in start.to_mapping().items()}
    held: int | None = None
    moves = 0

    def invalid(reason: str, line: int | None) -> PlanVerdict:
        return PlanVerdict("invalid", None, best, reason, line)

    for n, cmd in commands:
        if cmd.block not in start.blocks:
            return invalid(f"there is no {_colour(cmd.block)} in this task", n)
        if cmd.kind == "pick":
            if held is not None:
                return invalid(f"picks the {_colour(cmd.block)} while holding the {_colour(held)}", n)
            area = next(a for a, s in stacks.items() if cmd.block in s)
            if stacks[area][-1] != cmd.block:
                return invalid(f"the {_colour(cmd.block)} is under the {_colour(stacks[area][-1])}", n)
            stacks[area].pop()
            held = cmd.block
            continue
        if held != cmd.block:
            what = "nothing" if held is None else f"the {_colour(held)}"
            return invalid(f"places the {_colour(cmd.block)} while holding {what}", n)
        if isinstance(cmd.target, str):
            if stacks[cmd.target]:
                top = stacks[cmd.target][-1]
                return invalid(f"the {cmd.target} area is not empty (the {_colour(top)} is on top); "
                               f"the command must be 'on the {_colour(top)}'", n)
            stacks[cmd.target].append(held)
        else:
            if cmd.target == held:
                return invalid(f"places the {_colour(held)} on itself", n)
            area = next((a for a, s in stacks.items() if cmd.target in s), None)
            if area is None or stacks[area][-1] != cmd.target:
                return invalid(f"the {_colour(cmd.target)} is not clear", n)  # type: ignore[arg-type]
            if cmd.target < held:  # type: ignore[operator]
                return invalid(f"places the {_colour(held)} on the smaller {_colour(cmd.target)}", n)  # type: ignore[arg-type]
            stacks[area].append(held)
        held = None
        moves += 1
    if held is not None:
        return invalid(f"ends holding the {_colour(held)}", None)
    try:
        final = Configuration.from_mapping(stacks)
    except InvalidConfigurationError as err:  # cannot happen after the checks above
        return invalid(str(err), None)
    if final != target:
        return invalid(f"ends in {final}, not the goal {target}", None)
    return PlanVerdict("optimal" if moves == best else "suboptimal", moves, best)


def optimal_plan_text(initial: Configuration | Mapping[str, Sequence[int]],
                      goal: Configuration | Mapping[str, Sequence[int]]) -> str:
    """An optimal plan in the paper's command format (what PG-VLA is given)."""
    plan = solve(Configuration.coerce(initial), Configuration.coerce(goal))
    return "\n".join(line for m in plan for line in (m.pick_command(), m.place_command()))


# -- files and tables ------------------------------------------------------------------------


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _check_figure(doc: Any, where: str, field: str) -> None:
    """``doc`` is null or an object whose ``value`` is a finite number or null."""
    if doc is None:
        return
    if not isinstance(doc, dict):
        raise PlanFileError(f"{where}: {field!r} must be an object with a 'value', got {json.dumps(doc)}")
    value = doc.get("value")
    if value is not None and not (_number(value) and math.isfinite(value)):
        raise PlanFileError(f"{where}: {field}.value must be a finite number or null, got {json.dumps(value)}")


def _object(doc: Any, where: str, field: str) -> dict[str, Any]:
    if doc is None:
        return {}
    if not isinstance(doc, dict):
        raise PlanFileError(f"{where}: {field!r} must be an object, got {json.dumps(doc)}")
    return doc


def _check_plan_fields(rec: Mapping[str, Any], where: str) -> None:
    """Raise :class:`PlanFileError` for a ``planner``, ``latency_s`` or ``energy`` the tables cannot read."""
    if not isinstance(rec["planner"], str) or not rec["planner"].strip():
        raise PlanFileError(f"{where}: 'planner' must be a non-empty string, got {json.dumps(rec['planner'])}")
    if rec.get("error") is not None and not isinstance(rec["error"], str):
        raise PlanFileError(f"{where}: 'error' must be a string or null, got {json.dumps(rec['error'])}")
    latency = rec.get("latency_s")
    if latency is not None and not (_number(latency) and math.isfinite(latency) and latency >= 0):
        raise PlanFileError(f"{where}: 'latency_s' must be a finite number of seconds >= 0 (or null), "
                            f"got {json.dumps(latency)}")
    energy = rec.get("energy")
    if not energy:
        return
    energy = _object(energy, where, "energy")
    totals = _object(energy.get("totals"), where, "energy.totals")
    for kind in ("gpu", "cpu", "all"):
        figures = _object(totals.get(kind), where, f"energy.totals.{kind}")
        for key in ("mean_power_w", "energy_j"):
            _check_figure(figures.get(key), where, f"energy.totals.{kind}.{key}")
    for key, figure in _object(energy.get("utilization"), where, "energy.utilization").items():
        if key.startswith(("gpu:", "cpu:")):
            _check_figure(figure, where, f"energy.utilization.{key}")


def load_plans(paths: Iterable[Path | str]) -> list[dict[str, Any]]:
    """Plans-file records (see the module docstring), each with ``source`` ("file:line").

    A file named twice is read once; two rows of one planner with the same ``id`` (in one
    file or across files) are a :class:`PlanFileError` naming both, as a query counted twice
    would skew every percentage (``report`` refuses duplicate episodes the same way)."""
    records = []
    read: set[Path] = set()
    seen: dict[tuple[str, str], str] = {}
    for path in map(Path, paths):
        if path.resolve() in read:
            continue
        read.add(path.resolve())
        try:
            text = path.read_text()
        except OSError as err:
            raise PlanFileError(f"cannot read plans file {path}: {err.strerror or err}") from err
        for n, line in enumerate(text.splitlines(), 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError as err:
                raise PlanFileError(f"{path}:{n}: not valid JSON ({err.msg})") from err
            if not isinstance(rec, dict):
                raise PlanFileError(f"{path}:{n}: expected a JSON object")
            missing = [k for k in ("planner", "initial", "goal", "plan") if k not in rec]
            if missing:
                raise PlanFileError(f"{path}:{n}: missing {missing} (needs planner, initial, goal, plan)")
            if not isinstance(rec["plan"], str | list):
                raise PlanFileError(f"{path}:{n}: 'plan' must be text or a list of lines")
            if rec.get("plan_format", "commands") not in PLAN_FORMATS:
                raise PlanFileError(f"{path}:{n}: unknown 'plan_format' {json.dumps(rec['plan_format'])}; "
                                    f"valid formats are {list(PLAN_FORMATS)}")
            _check_plan_fields(rec, f"{path}:{n}")
            try:
                initial, goal = Configuration.coerce(rec["initial"]), Configuration.coerce(rec["goal"])
                optimal_distance(initial, goal)
            except (InvalidConfigurationError, TypeError, ValueError) as err:
                raise PlanFileError(f"{path}:{n}: bad initial/goal configuration: {err}") from err
            if rec.get("id") is not None:
                key = (str(rec["planner"]), str(rec["id"]))
                if key in seen:
                    raise PlanFileError(f"{path}:{n}: planner {key[0]!r} answers query {key[1]!r} a second time "
                                        f"(first at {seen[key]}); keep one row per query")
                seen[key] = f"{path}:{n}"
            records.append({**rec, "source": f"{path}:{n}"})
    if not records:
        raise PlanFileError("the plans file(s) hold no plans")
    return records


def _verdict(record: Mapping[str, Any], parse: str) -> PlanVerdict:
    if record.get("error"):
        best = optimal_distance(Configuration.coerce(record["initial"]), Configuration.coerce(record["goal"]))
        kind = f" ({record['error_kind']})" if isinstance(record.get("error_kind"), str) else ""
        return PlanVerdict("unparseable", None, best, f"no plan{kind}: {record['error']}", None)
    if record.get("plan_format", "commands") != "pddl":
        return classify_plan(record["initial"], record["goal"], record["plan"], parse)
    try:
        text = pddl_to_commands(record["initial"], record["plan"])
    except PddlPlanError as err:
        best = optimal_distance(Configuration.coerce(record["initial"]), Configuration.coerce(record["goal"]))
        kind = "unparseable" if err.kind == "unparseable" else "invalid"
        return PlanVerdict(kind, None, best, f"PDDL plan: {err}", err.line)
    v = classify_plan(record["initial"], record["goal"], text, "strict")
    if v.reason is None:
        return v
    # the converted text has two lines per step, not the PDDL plan's lines: report none
    return PlanVerdict(v.verdict, v.moves, v.optimal_moves, f"PDDL plan: {v.reason}", None)


def evaluate(records: Sequence[Mapping[str, Any]], parse: str = "strict") -> list[dict[str, Any]]:
    """One verdict record per plan record; command plans are read in ``parse`` mode."""
    if parse not in PARSE_MODES:
        raise ValueError(f"unknown parse mode {parse!r}; valid modes are {list(PARSE_MODES)}")
    out = []
    for r in records:
        v = _verdict(r, parse)
        out.append({"planner": r["planner"], "id": r.get("id"), "source": r.get("source"), **v.to_dict(),
                    "parse": "pddl" if r.get("plan_format") == "pddl" else parse})
    return out


def _pct(est, k: int) -> str:
    if est.value is None:
        return "n/a"
    return f"{est.value * 100:.0f} [{est.low * 100:.0f}, {est.high * 100:.0f}] ({k}/{est.n})"


COMBINED = "Invalid + unparseable (%)"  # the paper's "Invalid"


def _paper_pct(value: float | None) -> str:
    if value is None:
        return ""
    return f"{value:g} ({round(value * PAPER_PLAN_QUERIES / 100)}/{PAPER_PLAN_QUERIES})"


def quality_table(verdicts: Sequence[Mapping[str, Any]], paper: bool = False) -> tuple[Table, list[dict[str, Any]]]:
    """Table III: percent optimal / suboptimal / invalid / unparseable per planner (Wilson 95 % CI).

    Every cell names the plans behind it, ``(k/n)``: k plans of that verdict among the
    planner's n. With ``paper``, the paper's figures follow as columns, its Invalid on the
    row of invalid and unparseable together (what the paper's Invalid counts).
    """
    planners = list(dict.fromkeys(v["planner"] for v in verdicts))
    metrics = {f"{k.capitalize()} (%)": (k,) for k in VERDICTS}
    metrics[COMBINED] = ("invalid", "unparseable")
    rows: dict[str, list[str]] = {"Plans": [], **{m: [] for m in metrics}}
    records = []
    for p in planners:
        vs = [v for v in verdicts if v["planner"] == p]
        rows["Plans"].append(str(len(vs)))
        for metric, kinds in metrics.items():
            k = sum(v["verdict"] in kinds for v in vs)
            est = rate_ci(k, len(vs))
            rows[metric].append(_pct(est, k))
            records.append({"planner": p, "metric": "+".join(kinds), "value": est.value, "ci_low": est.low,
                            "ci_high": est.high, "count": k, "n": est.n})
    columns = planners + ([f"{p} (paper)" for p in PAPER_PLANNERS] if paper else [])
    paper_rows = {"Plans": (PAPER_PLAN_QUERIES,) * 3, "Optimal (%)": PAPER_PLANS["Optimal (%)"],
                  "Suboptimal (%)": PAPER_PLANS["Suboptimal (%)"], COMBINED: PAPER_PLANS["Invalid (%)"]}
    body = []
    for metric, cells in rows.items():
        extra = []
        if paper:
            ref = paper_rows.get(metric, (None,) * 3)
            extra = [str(x) if metric == "Plans" else _paper_pct(x) for x in ref]
        body.append((metric, cells + extra))
    notes = ["Percent of plans [95 % Wilson CI] (k/n: plans with that verdict / the planner's plans). A plan is "
             "simulated on the symbolic task: unparseable if a line is not a pick or place command (or the "
             "planner gave no answer), invalid if a command is illegal or the goal is not reached, optimal if it "
             "reaches the goal in the fewest moves, suboptimal otherwise. The paper's Invalid counts both invalid "
             "and unparseable plans: it is on the Invalid + unparseable row."]
    if paper:
        notes.append(f"(paper): the paper's Table III, {PAPER_PLAN_QUERIES} queries per model (its counts are its "
                     "percentages of 50); other hardware, other query images.")
    return Table("Table III: planning accuracy", columns, [("", body)], notes, group_header=None), records


def _fig(doc: Mapping[str, Any] | None, kind: str, key: str) -> float | None:
    if not doc:
        return None
    fig = (doc.get("totals", {}).get(kind) or {}).get(key) or {}
    return fig.get("value")


def _util(doc: Mapping[str, Any] | None, prefix: str) -> float | None:
    if not doc:
        return None
    vals = [f.get("value") for k, f in doc.get("utilization", {}).items()
            if k.startswith(prefix) and f.get("value") is not None]
    return sum(vals) / len(vals) if vals else None


def cost_table(records: Sequence[Mapping[str, Any]], paper: bool = False) -> tuple[Table, list[dict[str, Any]]] | None:
    """Table IV: mean per-query latency and GPU/CPU use, when the records carry them."""
    if not any("latency_s" in r or "energy" in r for r in records):
        return None
    planners = list(dict.fromkeys(r["planner"] for r in records))
    metrics = [
        ("Latency (s)", lambda r: r.get("latency_s"), 2),
        ("GPU util. (%)", lambda r: _util(r.get("energy"), "gpu:"), 1),
        ("GPU power (W)", lambda r: _fig(r.get("energy"), "gpu", "mean_power_w"), 1),
        ("GPU energy (J)", lambda r: _fig(r.get("energy"), "gpu", "energy_j"), 1),
        ("CPU util. (%)", lambda r: _util(r.get("energy"), "cpu:"), 1),
        ("CPU power (W)", lambda r: _fig(r.get("energy"), "cpu", "mean_power_w"), 1),
        ("CPU energy (J)", lambda r: _fig(r.get("energy"), "cpu", "energy_j"), 1),
        ("Total energy (J)", lambda r: _fig(r.get("energy"), "all", "energy_j"), 1),
    ]
    body, out = [], []
    for name, get, digits in metrics:
        cells = []
        for p in planners:
            vals = [float(v) for r in records if r["planner"] == p and (v := get(r)) is not None]
            est = mean_ci(vals, 0.0)
            cells.append("--" if est.value is None else f"{est.value:.{digits}f} (n={est.n})")
            out.append({"planner": p, "metric": name, "value": est.value, "ci_low": est.low, "ci_high": est.high,
                        "n": est.n})
        if paper:
            ref = PAPER_PLANS.get(name)
            cells += [("--" if ref is None or x is None else f"{x:g} (n={PAPER_PLAN_QUERIES})")
                      for x in (ref or (None, None, None))]
        body.append((name, cells))
    columns = planners + ([f"{p} (paper)" for p in PAPER_PLANNERS] if paper else [])
    notes = ["Mean per query (n: the queries with that figure); -- where the plans file has none (e.g. an API "
             "planner's hardware use, or a query without an answer's latency)."]
    return Table("Table IV: planner cost per query", columns, [("", body)], notes, group_header=None), out


def plan_tables(records: Sequence[Mapping[str, Any]], parse: str = "strict", paper: bool = False):
    """Verdicts, Table III (with its CSV records) and Table IV (or None) of plans records."""
    verdicts = evaluate(records, parse)
    t3 = quality_table(verdicts, paper)
    return verdicts, t3, cost_table(records, paper)


def write_plan_tables(out: Path | str, verdicts: Sequence[Mapping[str, Any]], t3, t4) -> list[Path]:
    """``plans.md/.tex/.csv``, ``plan_cost.md/.tex/.csv`` (with Table IV) and ``plan_verdicts.jsonl`` in ``out``."""
    from hanoi_env.benchmark.report.tables import to_latex, to_markdown, write_csv

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for stem, label, table in (("plans", "tab:hanoi_bench_plans", t3), ("plan_cost", "tab:hanoi_bench_plan_cost", t4)):
        if table is None:
            continue
        (out / f"{stem}.md").write_text(to_markdown(table[0]))
        (out / f"{stem}.tex").write_text(to_latex(table[0], label))
        write_csv(table[1], out / f"{stem}.csv")
        files += [out / f"{stem}.md", out / f"{stem}.tex", out / f"{stem}.csv"]
    with open(out / "plan_verdicts.jsonl", "w") as f:
        for v in verdicts:
            f.write(json.dumps(v) + "\n")
    return [*files, out / "plan_verdicts.jsonl"]
