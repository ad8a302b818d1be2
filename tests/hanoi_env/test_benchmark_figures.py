"""hanoi-bench report never hides a partial figure or a concurrent duration (issue points 1 and 2)."""

import json

import pytest
from test_benchmark_report import energy, row, write

from hanoi_env.benchmark.cli import main
from hanoi_env.benchmark.report import group_stats, load_groups, table2
from hanoi_env.benchmark.report.tables import to_markdown
from hanoi_env.benchmark.results import read_results

UNAVAILABLE = {"available": False, "reason": "episodes ran concurrently in 2 worker processes"}


def serial_then_workers(tmp_path):
    """4 serial episodes with their own energy, then 4 resumed with 2 workers (energy per segment only)."""
    serial = [row(i, True, 14, wall=2.5, e=energy(20.0 + i, 2.5)) for i in range(4)]
    workers = [row(i, True, 14, wall=5.4, e=UNAVAILABLE) for i in range(4, 8)]
    segs = [{"type": "segment", "status": "interrupted", "mode": "serial", "workers": 1, "episodes": [0, 1, 2, 3],
             "wall_time_s": 10.0, "energy": energy(90.0, 10.0)},
            {"type": "segment", "status": "completed", "mode": "processes", "workers": 2, "episodes": [4, 5, 6, 7],
             "wall_time_s": 11.0, "energy": energy(99.0, 11.0)}]
    return write(tmp_path / "nsm_hanoi3.jsonl", "nsm", "hanoi3", serial + workers, segments=segs)


def test_energy_over_some_episodes_says_so_in_the_cell_and_the_notes(tmp_path):
    serial_then_workers(tmp_path)
    (g,) = load_groups([tmp_path])
    st = group_stats(g.episodes, g.segments, g.expected)
    assert st.energy_kj.covers == 4 and st.n == 8
    md = to_markdown(table2([g])[0])
    assert "| Episode energy (kJ) | 0.021 [" in md and "(est.) (4 of 8) |" in md
    assert "| Total power (W) | " in md and md.count("(4 of 8)") >= 3  # energy, CPU and total power
    assert "Episode energy, CPU power and Total power of nsm on hanoi3 cover 4 of 8 episodes (the other 4: " \
           "episodes ran concurrently in 2 worker processes)" in md
    assert "of nsm (all settings) cover 4 of 8 episodes" in md  # the All settings power block too


def test_full_coverage_has_no_tag(tmp_path):
    write(tmp_path / "a.jsonl", "nsm", "hanoi3", [row(i, True, 14, e=energy(20.0, 2.5)) for i in range(3)])
    md = to_markdown(table2(load_groups([tmp_path]))[0])
    assert " of 3)" not in md and "cover " not in md and "ran concurrently" not in md.lower() and "workers)" not in md


def test_concurrent_durations_are_flagged_with_how_energy_is_attributed(tmp_path):
    serial_then_workers(tmp_path)
    md = to_markdown(table2(load_groups([tmp_path]))[0])
    assert "| Duration (s) | 4.0 [" in md and "(4 of 8 concurrent) |" in md
    assert "- Ran concurrently: durations include" in md  # one note for every concurrent cell, naming them
    assert "nsm on hanoi3 (4 of 8 episodes: 4 with 2 worker processes)" in md
    assert "not comparable with serial ones" in md and "cover the others only" in md
    # all concurrent, energy only per segment: the cell says the worker count and the note the run share
    rows = [row(i, True, 14, wall=5.0, e=UNAVAILABLE) | {"concurrency": {"mode": "processes", "workers": 2,
                                                                          "cpus": 2}} for i in range(2)]
    seg = {"type": "segment", "status": "completed", "mode": "processes", "workers": 2, "episodes": [0, 1],
           "wall_time_s": 6.0, "energy": energy(60.0, 6.0)}
    write(tmp_path / "b" / "p.jsonl", "nsm", "move", rows, segments=[seg])
    md = to_markdown(table2(load_groups([tmp_path / "b"]))[0])
    assert "| Duration (s) | 5.0 [5.0, 5.0] (2 workers) |" in md
    assert "2 with 2 worker processes on 2 CPUs" in md and "divided over its episodes" in md


def test_rows_record_their_concurrency_and_a_resumed_run_with_workers_is_flagged(tmp_path, capsys):
    out = tmp_path / "r"
    base = ["run", "--agent", "random", "--setting", "move", "--episodes", "4", "--out", str(out), "--no-progress",
            "--idle-seconds", "0", "--no-progress-limit", "20"]
    assert main(base) == 0
    path = out / "random_move.jsonl"
    lines = path.read_text().splitlines()
    serial = [json.loads(x) for x in lines if '"type":"episode"' in x]
    assert all(r["concurrency"]["mode"] == "serial" and r["concurrency"]["workers"] == 1 for r in serial)
    # as if the serial run had been killed after 2 episodes
    path.write_text("\n".join(x for x in lines if '"episode":2,' not in x and '"episode":3,' not in x
                              and '"type":"segment"' not in x) + "\n")
    assert main([*base, "--resume", "--workers", "2"]) == 0
    rows = read_results(path).episodes
    assert [r["concurrency"]["workers"] for r in rows] == [1, 1, 2, 2]
    assert rows[2]["concurrency"]["mode"] == "processes"
    rep = tmp_path / "rep"
    assert main(["report", str(out), "--out", str(rep), "--no-plots"]) == 0
    md = (rep / "table2.md").read_text()
    assert "(2 of 4 concurrent)" in md and "(2 of 4 episodes: 2 with 2 worker processes" in md
    if serial[0]["energy"]["available"]:
        assert "(2 of 4) |" in md and "cover 2 of 4 episodes" in md
    else:
        pytest.skip("energy-meter not installed: the coverage part needs per-episode energy")


def test_all_settings_power_covers_every_settings_run_share(tmp_path):
    """Each setting numbers its episodes from 0: a segment's share covers its own setting's only."""
    for setting, power in (("move", 6.0), ("hanoi3", 9.0)):
        rows = [row(i, True, 14, wall=5.0, e=UNAVAILABLE) | {"concurrency": {"mode": "processes", "workers": 2,
                                                                              "cpus": 2}} for i in range(2)]
        seg = {"type": "segment", "status": "completed", "mode": "processes", "workers": 2, "episodes": [0, 1],
               "wall_time_s": 10.0, "energy": energy(power * 10.0, 10.0)}
        write(tmp_path / f"nsm_{setting}.jsonl", "nsm", setting, rows, segments=[seg])
    md = to_markdown(table2(load_groups([tmp_path]))[0])
    assert "(all settings) cover" not in md  # all 4 episodes are covered, not 2 of 4
    all_settings = md.split("| Individual Move")[0]
    assert "| Total power (W) | 7.5 (est.) (run share) |" in all_settings, all_settings
