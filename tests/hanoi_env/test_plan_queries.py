"""hanoi-bench plan-queries (issue 15, point 1) and Tables III/IV in `hanoi-bench report` (point 5).

The paper's set is checked as specifications (no rendering); a 2-query random set is
rendered for real (64 px, one env) and its manifest read back, resumed and re-rendered.
"""

import json
from collections import Counter

import numpy as np
import pytest

from hanoi_env.benchmark.cli import main
from hanoi_env.benchmark.errors import PlanFileError, UsageError
from hanoi_env.benchmark.plans.grading import optimal_plan_text
from hanoi_env.benchmark.plans.queries import (
    PAPER_CONFIGURATIONS,
    QuerySetError,
    load_manifest,
    query_specs,
    render_queries,
)
from hanoi_env.task import Configuration, optimal_distance


def test_the_papers_query_set():
    specs = query_specs("paper")
    assert len(specs) == 50 and len({s.id for s in specs}) == 50
    assert Counter(s.group for s in specs) == {name: 10 for name, _ in PAPER_CONFIGURATIONS}
    assert [ids for _, ids in PAPER_CONFIGURATIONS] == [(1, 2, 3), (1, 2, 4), (1, 3, 4), (2, 3, 4), (1, 2, 3, 4)]
    for s in specs:  # the tower on the left area to the tower on the right, as the released demonstrations
        assert Configuration.coerce(s.initial) == Configuration.tower(s.blocks, "left")
        assert Configuration.coerce(s.goal) == Configuration.tower(s.blocks, "right")
        assert s.optimal_moves == 2 ** len(s.blocks) - 1
    assert Counter(s.optimal_moves for s in specs) == {7: 40, 15: 10}
    seeds = [x for s in specs for x in (s.initial_seed, s.goal_seed)]
    assert len(set(seeds)) == 100 and min(seeds) == 0  # every image its own reset seed
    assert [s.id for s in query_specs("paper", pairs=2)][:3] == ["brg-00", "brg-01", "bry-00"]
    assert query_specs("paper", seed=5)[0].initial_seed == 5


def test_random_sets_are_seeded():
    a = query_specs("random", n_blocks=5, queries=20, seed=3)
    assert a == query_specs("random", n_blocks=5, queries=20, seed=3) != query_specs("random", n_blocks=5, queries=20)
    for s in a:
        start, goal = Configuration.coerce(s.initial), Configuration.coerce(s.goal)
        assert s.blocks == (1, 2, 3, 4, 5) and goal == Configuration.tower(s.blocks, "right") and start != goal
        assert s.optimal_moves == optimal_distance(start, goal)
    b = query_specs("random", n_blocks=4, queries=10, goal="random")
    assert len({json.dumps(s.goal) for s in b}) > 1 and all(s.initial != s.goal for s in b)


@pytest.mark.parametrize(("argv", "message"), [
    (["--n-blocks", "4"], "--n-blocks only go with --set random"),
    (["--set", "random", "--pairs", "2"], "--pairs only go with --set paper"),
    (["--set", "random", "--n-blocks", "8"], "--n-blocks must be 1..7"),
])
def test_plan_queries_usage_errors(tmp_path, capsys, argv, message):
    assert main(["plan-queries", "--out", str(tmp_path / "q"), *argv]) == 2
    assert message in capsys.readouterr().err
    with pytest.raises(UsageError, match="unknown query set"):
        query_specs("gpt")


def test_render_a_small_set_and_read_the_manifest_back(tmp_path, capsys):
    out = tmp_path / "q"
    argv = ["plan-queries", "--out", str(out), "--set", "random", "--n-blocks", "3", "--queries", "2",
            "--seed", "7", "--camera-size", "64", "--no-bars"]
    assert main(argv) == 0
    assert "2 queries (2 rendered now, 0 already there)" in capsys.readouterr().err
    doc = load_manifest(out)
    specs = query_specs("random", n_blocks=3, queries=2, seed=7)
    assert doc["queries"] == [s.to_dict() for s in specs]
    assert doc["camera"] == "agentview" and doc["image_size"] == [64, 64] and doc["orientation"] == "upright"
    assert [p["colour"] for p in doc["palette"]] == ["blue", "red", "green", "yellow", "purple", "orange", "cyan"]
    import cv2

    frames = {}
    for q in doc["queries"]:
        for key in ("initial_image", "goal_image"):
            img = cv2.imread(str(out / q[key]))
            assert img is not None and img.shape == (64, 64, 3)
            frames[q["id"], key] = img[..., ::-1]
        assert not np.array_equal(frames[q["id"], "initial_image"], frames[q["id"], "goal_image"])
    # an image is what the env shows after a reset to the recorded configuration and seed
    import gymnasium as gym

    q = doc["queries"][1]
    env = gym.make("HanoiRobosuite-v0", n_blocks=3, block_ids=[1, 2, 3], cameras=("agentview_image",), camera_size=64)
    obs, _ = env.reset(seed=q["goal_seed"], options={"initial": q["goal"], "goal": q["initial"]})
    env.close()
    assert np.array_equal(obs["agentview_image"], frames[q["id"], "goal_image"])
    # a rerun renders only what is missing; other options are refused
    (out / doc["queries"][0]["goal_image"]).unlink()
    assert render_queries(out, "random", n_blocks=3, queries=2, seed=7, camera_size=64, progress=False)[1] == 1
    assert render_queries(out, "random", n_blocks=3, queries=2, seed=7, camera_size=64, progress=False)[1] == 0
    with pytest.raises(QuerySetError, match=r"other options \(seed: \{'seed': 7\}\)"):
        render_queries(out, "random", n_blocks=3, queries=2, seed=8, camera_size=64, progress=False)


def test_the_manifest_feeds_the_plans_file(tmp_path):
    # what a planner writes from a manifest row is what `hanoi-bench plans` reads
    from hanoi_env.benchmark.plans.grading import evaluate, load_plans

    spec = query_specs("random", n_blocks=4, queries=1, seed=1)[0]
    row = {"planner": "oracle", "id": spec.id, "initial": spec.initial, "goal": spec.goal,
           "plan": optimal_plan_text(spec.initial, spec.goal), "prompt_version": "hanoi-commands-v1",
           "backend": {"backend": "openai"}, "wall_s": 1.0, "error": None}
    path = tmp_path / "plans.jsonl"
    path.write_text(json.dumps(row) + "\n")
    (v,) = evaluate(load_plans([path]))
    assert v["verdict"] == "optimal" and v["optimal_moves"] == spec.optimal_moves


def test_report_writes_tables_iii_and_iv_with_paper_columns(tmp_path, capsys):
    from test_benchmark_report import row, write

    write(tmp_path / "res" / "nsm_hanoi3.jsonl", "nsm", "hanoi3", [row(i, True, 14) for i in range(2)])
    tower, goal = {"left": [3, 2, 1]}, {"right": [3, 2, 1]}
    plans = tmp_path / "plans.jsonl"
    plans.write_text("\n".join(json.dumps(r) for r in [
        {"planner": "vlm", "id": "a", "initial": tower, "goal": goal, "plan": optimal_plan_text(tower, goal),
         "latency_s": 2.0},
        {"planner": "vlm", "id": "b", "initial": tower, "goal": goal, "plan": "", "error": "HTTP 429",
         "latency_s": None}]) + "\n")
    assert main(["report", str(tmp_path / "res"), "--out", str(tmp_path / "rep"), "--no-plots", "--paper",
                 "--plans", str(plans)]) == 0
    report = (tmp_path / "rep" / "report.md").read_text()
    assert "| Optimal (%) | 50 [9, 91] (1/2) | 84 (42/50) | 0 (0/50) | 0 (0/50) |" in report
    assert "| Invalid + unparseable (%) | 50 [9, 91] (1/2) | 16 (8/50) | 100 (50/50) | 100 (50/50) |" in report
    assert "| Latency (s) | 2.00 (n=1) | 63.1 (n=50) |" in report and "Plans files: " in report
    for name in ("plans.md", "plans.tex", "plans.csv", "plan_cost.md", "plan_verdicts.jsonl"):
        assert (tmp_path / "rep" / name).exists()
    csv = (tmp_path / "rep" / "plans.csv").read_text()
    assert "vlm,invalid+unparseable,0.5," in csv and ",1,2" in csv
    plans.write_text('{"planner": "vlm"}\n')
    with pytest.raises(PlanFileError, match="missing"):
        from hanoi_env.benchmark.report import write_report

        write_report([tmp_path / "res"], tmp_path / "rep2", plans=[plans], plots=False)
    assert not (tmp_path / "rep2").exists()  # a bad plans file fails before anything is written


def test_overwrite_replaces_the_set(tmp_path):
    out = tmp_path / "q"
    render_queries(out, "random", n_blocks=2, queries=2, seed=0, camera_size=32, progress=False)
    render_queries(out, "random", n_blocks=2, queries=1, seed=4, camera_size=32, progress=False, overwrite=True)
    assert len(load_manifest(out)["queries"]) == 1
    assert sorted(p.name for p in (out / "images").iterdir()) == ["r2-000_goal.png", "r2-000_initial.png"]
    assert load_manifest(out)["options"]["seed"] == 4
