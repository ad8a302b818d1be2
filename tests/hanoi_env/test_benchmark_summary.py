"""hanoi-bench summary.json: per setting and agent, in the shape of lerobot-eval's eval_info.json (point 11)."""

import json

from test_benchmark_report import energy, row, write

from hanoi_env.benchmark.cli import main
from hanoi_env.benchmark.report import load_groups, summary_doc


def test_run_writes_a_summary_per_setting_and_agent(tmp_path):
    out = tmp_path / "r"
    assert main(["run", "--agent", "random", "--setting", "move,hanoi3", "--episodes", "2", "--out", str(out),
                 "--no-progress", "--no-energy", "--no-progress-limit", "20"]) == 0
    doc = json.loads((out / "summary.json").read_text())
    assert doc["format"] == "hanoi-bench-summary" and doc["version"] == 1 and doc["protocol"]["name"] == "paper"
    assert [(t["agent"], t["task_group"]) for t in doc["per_task"]] == [("random", "move"), ("random", "hanoi3")]
    m = doc["per_group"]["hanoi3"]["random"]
    assert m["n_episodes"] == 2 and m["expected_episodes"] == 2 and m["pc_success"] == 0.0
    assert m["success_rate"]["value"] == 0.0 and m["success_rate"]["ci_high"] > 0  # Wilson interval
    assert 0.0 <= m["avg_advancement"]["value"] <= 1.0 and m["duration_s"]["value"] > 0
    assert m["eval_s"] > 0 and m["eval_ep_s"] == m["eval_s"] / 2 and m["video_paths"] == []
    assert m["terminations"]["no_progress"] == 2
    assert m["energy_kj"]["value"] is None and "--no-energy" in m["energy_kj"]["reason"]
    assert doc["overall"]["n_episodes"] == 4 and doc["overall"] == doc["per_agent"]["random"]
    # report writes one too, for everything it reports
    assert main(["report", str(out), "--out", str(tmp_path / "rep"), "--no-plots"]) == 0
    rep = json.loads((tmp_path / "rep" / "summary.json").read_text())
    assert rep["per_group"] == doc["per_group"]


def test_summary_numbers_and_partial_energy(tmp_path):
    rows = [row(i, i < 3, 14 if i < 3 else 7, wall=2.0, e=energy(20.0, 2.0) if i < 2 else None) for i in range(4)]
    write(tmp_path / "a.jsonl", "nsm", "hanoi3", rows)
    write(tmp_path / "b.jsonl", "scripted", "hanoi3", [row(0, True, 14)], privileged=True)
    doc = summary_doc(load_groups([tmp_path]))
    nsm = doc["per_group"]["hanoi3"]["nsm"]
    assert nsm["pc_success"] == 75.0 and nsm["avg_advancement"]["value"] == (3 + 0.5) / 4
    assert nsm["energy_kj"]["value"] == 0.02 and nsm["energy_kj"]["covers"] == 2 and nsm["energy_kj"]["of"] == 4
    assert doc["overall"] is None and set(doc["per_agent"]) == {"nsm", "scripted (privileged)"}
    assert json.loads(json.dumps(doc, allow_nan=False)) == doc
