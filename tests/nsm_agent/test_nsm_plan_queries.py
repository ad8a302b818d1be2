"""`nsm-agent plan-queries`: the shipped model's symbolic planner on a query manifest (issue 15).

The manifest is written by hand in the documented format (docs/formats/plan_queries.md), so
this runs where nsm-agent is installed alone; the plans are checked by replaying them on the
configurations with the learned domain's step roles (tests/integration checks the same
plans through `hanoi-bench plans`).
"""

import json

import pytest

from nsm_agent.cli import main
from nsm_agent.model import ModelError, default_model_dir, read_manifest

PALETTE = [{"id": i, "colour": c, "half_size": h} for i, c, h in
           [(1, "blue", 0.02), (2, "red", 0.0225), (3, "green", 0.025), (4, "yellow", 0.0275), (5, "purple", 0.03)]]
QUERIES = [("bry-00", {"left": [4, 2, 1], "middle": [], "right": []},
            {"left": [], "middle": [], "right": [4, 2, 1]}, 7),
           ("r4-000", {"left": [4], "middle": [3, 1], "right": [2]},
            {"left": [], "middle": [], "right": [4, 3, 2, 1]}, None)]


def _shipped_model():
    try:
        read_manifest(default_model_dir())
    except ModelError as err:
        pytest.skip(f"no shipped NSM model: {err}")


def _replay(initial, plan_lines):
    stacks = {a: list(s) for a, s in initial.items()}
    for line in plan_lines:
        args = line.strip("()").split()[1:]
        blocks = [int(a[5:]) for a in args if a.startswith("block")]
        moved = next(b for b in blocks if any(s and s[-1] == b for s in stacks.values()))
        src = next(a for a, s in stacks.items() if s and s[-1] == moved)
        dest = next((a for a, s in stacks.items() if a != src and (f"block{s[-1]}" in args if s else a in args)), None)
        assert dest is not None, line
        assert not stacks[dest] or stacks[dest][-1] > moved, f"{line}: larger on smaller"
        stacks[dest].append(stacks[src].pop())
    return stacks


def test_a_pddl_plan_per_query(tmp_path, capsys):
    _shipped_model()
    manifest = {"format": "hanoi-plan-queries", "version": 1, "palette": PALETTE,
                "queries": [{"id": q, "group": q[:3], "initial": a, "goal": b, "optimal_moves": m,
                             "initial_image": f"images/{q}_initial.png", "goal_image": f"images/{q}_goal.png"}
                            for q, a, b, m in QUERIES]}
    (tmp_path / "q").mkdir()
    (tmp_path / "q" / "manifest.json").write_text(json.dumps(manifest))
    out = tmp_path / "nsm.jsonl"
    assert main(["plan-queries", "--queries", str(tmp_path / "q"), "--out", str(out)]) == 0
    assert "2 PDDL plans" in capsys.readouterr().err
    rows = [json.loads(x) for x in out.read_text().splitlines()]
    assert [r["id"] for r in rows] == ["bry-00", "r4-000"]
    for r, (_, initial, goal, moves) in zip(rows, QUERIES, strict=True):
        assert r["planner"] == "nsm" and r["plan_format"] == "pddl" and r["latency_s"] >= 0
        lines = r["plan"].splitlines()
        assert moves is None or len(lines) == moves
        assert _replay(initial, lines) == goal
        assert (r["backend"]["backend"] == "nsm"
                and r["backend"]["planner"] in ("fast-downward", "pyperplan", "metric-ff"))


def test_not_a_query_folder(tmp_path, capsys):
    assert main(["plan-queries", "--queries", str(tmp_path), "--out", str(tmp_path / "x.jsonl")]) == 2
    assert "manifest.json: no such file" in capsys.readouterr().err
    (tmp_path / "manifest.json").write_text('{"format": "other"}')
    assert main(["plan-queries", "--queries", str(tmp_path), "--out", str(tmp_path / "x.jsonl")]) == 2
    assert "not a hanoi-plan-queries version 1 manifest" in capsys.readouterr().err
