"""hanoi-bench report: statistics, Table II cells, merging, energy shares, Table I, formats.

Built from hand-written results rows (no simulator), so every number is known.
"""

import json

import pytest
from scipy import stats as scipy_stats

from hanoi_env.benchmark.errors import ResultsFormatError
from hanoi_env.benchmark.protocols import get_protocol
from hanoi_env.benchmark.report import (
    group_stats,
    load_groups,
    table2,
    training_table,
    write_report,
)
from hanoi_env.benchmark.report.stats import mean_ci, rate_ci, wilson
from hanoi_env.benchmark.report.tables import Table, to_latex, to_markdown
from hanoi_env.benchmark.results import ResultsWriter, make_header
from hanoi_env.benchmark.settings import episode_specs


def fig(value, unit, provenance="estimated", note=None):
    return {"value": value, "unit": unit, "provenance": provenance if value is not None else "unavailable",
            "approximate": False, "note": note}


def energy(total_j, duration, gpu_w=None):
    return {"available": True, "duration_s": duration, "total_j": fig(total_j, "J"), "net_j": fig(total_j / 2, "J"),
            "gpu_j": fig(None, "J", note="no gpu device measured here"), "cpu_j": fig(total_j, "J"),
            "total_power_w": fig(total_j / duration, "W"),
            "gpu_power_w": fig(gpu_w, "W", "counter", note=None if gpu_w else "no gpu device measured here"),
            "cpu_power_w": fig(total_j / duration, "W"), "idle_power_w": fig(1.0, "W"), "devices": ["cpu:all"],
            "notes": []}


def row(i, success, completed, total=14, wall=10.0, e=None, termination=None):
    return {"type": "episode", "episode": i, "seed": i, "success": success, "subtasks_completed": completed,
            "subtasks_total": total, "advancement": completed / total, "steps": 200 * (i + 1),
            "sim_time_s": 10.0 * (i + 1), "wall_time_s": wall,
            "termination": termination or ("success" if success else "no_progress"),
            "energy": e or {"available": False, "reason": "energy-meter is not installed"}, "video": None}


def write(path, agent, setting, rows, episodes=None, segments=(), privileged=False):
    specs = episode_specs(setting, "tower", episodes or len(rows))
    header = make_header(
        agent={"name": agent, "target": f"m:{agent}", "options": {}, "distribution": None,
               "label": agent + (" (privileged)" if privileged else ""), "privileged": privileged, "cameras": [],
               "planner_guided": False},
        setting={"name": setting, "n_blocks": 3, "task": "hanoi" if setting != "move" else "move",
                 "title": {"move": "Individual Move", "hanoi3": "3-Block Hanoi"}[setting], "start": "tower"},
        key=setting, env={"obs_mode": "rgb", "no_progress_limit": 750}, limits={"max_steps": None, "max_seconds": None},
        base_seed=0, specs=specs, protocol=get_protocol("paper").to_dict())
    with ResultsWriter(path, header) as w:
        for r in rows:
            w.write(r)
        for s in segments:
            w.write(s)
    return path


def test_wilson_and_t_intervals():
    lo, hi = wilson(8, 10)
    assert (round(lo, 3), round(hi, 3)) == (0.490, 0.943)
    assert wilson(0, 50)[0] == 0.0 and wilson(50, 50)[1] == 1.0
    assert round(wilson(0, 50)[1], 4) == 0.0713
    e = rate_ci(47, 50)
    assert e.value == 0.94 and e.low < 0.94 < e.high
    values = [0.2, 0.4, 0.9, 1.0, 1.0]
    m = mean_ci(values)
    lo, hi = scipy_stats.t.interval(0.95, len(values) - 1, loc=sum(values) / 5, scale=scipy_stats.sem(values))
    assert m.value == pytest.approx(0.7) and m.low == pytest.approx(lo) and m.high == pytest.approx(hi)
    assert mean_ci(values, 0.0, 1.0).high == 1.0
    assert mean_ci([3.0]).low is None and mean_ci([]).value is None


def test_table2_cells(tmp_path):
    rows = [row(i, i < 8, 14 if i < 8 else 4, wall=10.0 + i, e=energy(1000.0 + 100 * i, 10.0 + i)) for i in range(10)]
    write(tmp_path / "a_hanoi3.jsonl", "nsm", "hanoi3", rows)
    (g,) = load_groups([tmp_path])
    st = group_stats(g.episodes, g.segments, g.expected)
    assert st.success.value == 0.8 and st.energy_kj.provenance == "estimated"
    assert st.energy_kj.estimate.value == pytest.approx(1.45)
    table, records = table2([g])
    md = to_markdown(table)
    assert "| Success (%) | 80.0 [49.0, 94.3] |" in md
    adv = mean_ci([1.0] * 8 + [4 / 14] * 2, 0.0, 1.0)
    assert f"| Advancement (%) | {adv.value * 100:.1f} [{adv.low * 100:.1f}, {adv.high * 100:.1f}] |" in md
    assert "| Episode energy (kJ) | 1.450 [" in md and "(est.)" in md
    assert ("| GPU power (W) | n/a |" in md
            and "GPU power unavailable (no gpu device measured here): nsm on hanoi3" in md)
    rec = next(r for r in records if r["metric"] == "success_rate")
    assert rec["value"] == 0.8 and round(rec["ci_low"], 3) == 0.490 and rec["n"] == 10
    assert next(r for r in records if r["metric"] == "termination_no_progress")["value"] == 2


def test_gpu_power_counter_and_paper_columns(tmp_path):
    rows = [row(i, True, 14, e=energy(2000.0, 10.0, gpu_w=70.0 + i)) for i in range(3)]
    write(tmp_path / "v.jsonl", "vla-e2e", "hanoi3", rows)
    table, _ = table2(load_groups([tmp_path]), paper=True)
    md = to_markdown(table)
    assert "| GPU power (W) | 71.0 [68.5, 73.5] | 72.4 | 70.8 | 0 |" in md  # counter: no tag
    assert "| Success (%) | 100.0 [43.9, 100.0] | 34 | 0 | 95 |" in md
    assert "(paper): the paper's published figures" in md


def test_concurrent_runs_report_a_run_share(tmp_path):
    seg = {"type": "segment", "status": "completed", "mode": "processes", "workers": 2, "episodes": [0, 1, 2, 3],
           "wall_time_s": 20.0, "energy": energy(4000.0, 20.0),
           "power_trace": {"cpu:all": {"t": [0, 1], "power_w": [5, 6]}}}
    rows = [row(i, True, 14, e={"available": False, "reason": "episodes ran concurrently"}) for i in range(4)]
    write(tmp_path / "p.jsonl", "nsm", "hanoi3", rows, segments=[seg])
    (g,) = load_groups([tmp_path])
    st = group_stats(g.episodes, g.segments)
    assert st.energy_kj.share and st.energy_kj.estimate.value == pytest.approx(1.0)
    assert st.total_w.estimate.value == pytest.approx(200.0)
    md = to_markdown(table2([g])[0])
    assert "| Episode energy (kJ) | 1.000 (est.) (run share) |" in md


def test_shards_merge_and_duplicates_are_refused(tmp_path):
    write(tmp_path / "s1.jsonl", "nsm", "hanoi3", [row(0, True, 14), row(1, False, 2)], episodes=4)
    write(tmp_path / "s2.jsonl", "nsm", "hanoi3", [row(2, True, 14)], episodes=4)
    (g,) = load_groups([tmp_path / "s1.jsonl", tmp_path / "s2.jsonl"])
    assert [r["episode"] for r in g.episodes] == [0, 1, 2]
    md = to_markdown(table2([g])[0])
    assert "| 3-Block Hanoi | Episodes | 3 of 4 |" in md and "3 of 4 episodes (an unfinished run)" in md
    write(tmp_path / "s3.jsonl", "nsm", "hanoi3", [row(2, False, 0)], episodes=4)
    with pytest.raises(ResultsFormatError, match=r"repeats episode\(s\) \[2\]"):
        load_groups([tmp_path])
    (tmp_path / "s3.jsonl").unlink()
    write(tmp_path / "s3.jsonl", "nsm", "hanoi3", [row(3, False, 0)], episodes=5)
    with pytest.raises(ResultsFormatError, match="run differently"):
        load_groups([tmp_path])


def test_columns_and_settings_order(tmp_path):
    write(tmp_path / "1.jsonl", "scripted", "hanoi3", [row(0, True, 14)], privileged=True)
    write(tmp_path / "2.jsonl", "nsm", "hanoi3", [row(0, True, 14)])
    write(tmp_path / "3.jsonl", "nsm", "move", [row(0, True, 2, total=2)])
    groups = load_groups([tmp_path])
    table, _ = table2(groups)
    assert table.columns == ["nsm", "scripted (privileged)"]
    assert [t for t, _ in table.groups] == ["All settings", "Individual Move", "3-Block Hanoi"]
    md = to_markdown(table)
    assert "| Individual Move | Episodes | 1 |  |" in md  # scripted has no move results
    assert "(privileged): the agent reads true block poses" in md


def test_markdown_and_latex_rendering():
    t = Table("T: 50% & more", ["a_b", "c"],
              [("G1", [("m%", ["1", "2"]), ("n", ["3", "4"])]), ("G2", [("o", ["5", "6"])])], ["x_y"])
    md = to_markdown(t)
    assert (md.splitlines()[2] == "| Setting | Metric | a_b | c |" and "| G1 | m% | 1 | 2 |" in md
            and "|  | n | 3 | 4 |" in md)
    tex = to_latex(t, "tab:x")
    assert r"\caption{T: 50\% \& more}" in tex and r"\textbf{a\_b}" in tex
    assert r"\multirow{2}{*}{G1} & m\% & 1 & 2 \\" in tex and r"\label{tab:x}" in tex
    assert tex.count(r"\midrule") == 2


def window_doc(duration_s, gpu_j, cpu_j, cpu_prov="estimated"):
    def total(kind, j):
        if j is None:
            f = fig(None, "J", note=f"no {kind} device measured here")
            return {"kind": kind, "devices": [], "excluded": [], "complete": True, "energy_j": f,
                    "mean_power_w": fig(None, "W", note=f["note"]), "idle_power_w": f, "idle_energy_j": f,
                    "net_energy_j": f}
        return {"kind": kind, "devices": [f"{kind}:0"], "excluded": [], "complete": True,
                "energy_j": fig(j, "J", cpu_prov if kind == "cpu" else "counter"),
                "mean_power_w": fig(j / duration_s, "W", cpu_prov if kind == "cpu" else "counter"),
                "idle_power_w": fig(1, "W"), "idle_energy_j": fig(1, "J"), "net_energy_j": fig(j, "J")}

    all_j = (gpu_j or 0) + cpu_j
    return {"format": "energy-meter-window", "version": 1, "name": "total", "started_at": "2026-01-01T00:00:00+00:00",
            "start_s": 0.0, "duration_s": duration_s, "sampling": {"rate_hz": 10, "period_s": 0.1},
            "idle_baseline": None, "devices": [],
            "totals": {"gpu": total("gpu", gpu_j), "cpu": total("cpu", cpu_j), "dram": total("dram", None),
                       "all": {**total("all", all_j), "energy_j": fig(all_j, "J", cpu_prov)}},
            "utilization": {"cpu:all": fig(3.12, "%", "counter"),
                            **({"gpu:0": fig(100.0, "%", "integrated")} if gpu_j else {})},
            "notes": []}


def test_training_table_from_energy_meter_documents(tmp_path):
    vla = tmp_path / "vla.json"
    vla.write_text(json.dumps({"format": "energy-meter-run", "version": 1, "status": "completed",
                               "result": window_doc(145560.0, 61.7e6, 6.8e6, "counter")}))
    nsm = tmp_path / "nsm.json"
    nsm.write_text(json.dumps(window_doc(2040.0, None, 0.2e6)))
    table, records = training_table([("E2E-VLA", vla), ("NSM", nsm)])
    md = to_markdown(table)
    assert "| Time | 1d 16h 26m | 34m |" in md
    assert "| GPU energy (MJ) | 61.700 | n/a |" in md
    assert "| CPU energy (MJ) | 6.800 | 0.200 (est.) |" in md
    assert "| GPU mean util. (%) | 100.0 | n/a |" in md
    assert "| Total energy (MJ) | 68.500 | 0.200 (est.) |" in md
    assert any(r["agent"] == "NSM" and r["metric"] == "cpu_energy_j" and r["value"] == 0.2e6 for r in records)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "hanoi-bench-results"}))
    with pytest.raises(ResultsFormatError, match="energy-meter-run or energy-meter-window"):
        training_table([("x", bad)])


def test_the_sessions_of_one_training_add_up_under_one_label(tmp_path):
    """A resumed fine-tuning writes training_energy.json, training_energy.session2.json, ...:
    given under one label they are one column, times and energies summed."""
    first, second, other = tmp_path / "s1.json", tmp_path / "s2.json", tmp_path / "o.json"
    first.write_text(json.dumps(window_doc(3600.0, None, 30e3)))
    second.write_text(json.dumps({"format": "energy-meter-run", "version": 1, "status": "completed",
                                  "result": window_doc(1800.0, None, 15e3)}))
    other.write_text(json.dumps(window_doc(600.0, None, 5e3)))
    table, records = training_table([("act-e2e", first), ("nsm", other), ("act-e2e", second)])
    md = to_markdown(table)
    assert table.columns == ["act-e2e", "nsm"]
    assert "| Time | 1h 30m | 10m |" in md
    assert "| CPU energy (MJ) | 0.045 (est.) | 0.0050 (est.) |" in md
    assert "| CPU mean power (W) | 8.3 (est.) | 8.3 (est.) |" in md  # 45 kJ over 5400 s
    assert "| CPU mean util. (%) | 3.12 | 3.12 |" in md  # the time-weighted mean of equal values
    assert "2 sessions added up" in md
    total = next(r for r in records if r["agent"] == "act-e2e" and r["metric"] == "cpu_energy_j")
    assert total["value"] == 45e3 and total["provenance"] == "estimated"


def test_training_table_from_a_real_energy_meter_run(tmp_path):
    em = pytest.importorskip("energy_meter")
    with em.EnergyMeter(rate_hz=20) as meter:
        sum(i * i for i in range(200000))
    path = tmp_path / "train.json"
    path.write_text(meter.result.to_json())
    md = to_markdown(training_table([("mine", path)])[0])
    assert "| Time | 0s |" in md or "| Time | 1s |" in md


def test_write_report_files(tmp_path):
    rows = [row(i, i % 2 == 0, 14 if i % 2 == 0 else 4, e=energy(1500.0, 12.0)) for i in range(6)]
    seg = {"type": "segment", "status": "completed", "mode": "serial", "workers": 1, "episodes": list(range(6)),
           "wall_time_s": 72.0, "energy": energy(9000.0, 72.0),
           "power_trace": {"cpu:all": {"t": [0.0, 1.0, 2.0], "power_w": [7.0, 7.5, 7.2]}}}
    write(tmp_path / "res" / "nsm_hanoi3.jsonl", "nsm", "hanoi3", rows, segments=[seg])
    train = tmp_path / "t.json"
    train.write_text(json.dumps(window_doc(600.0, None, 1e4)))
    out = write_report([tmp_path / "res"], tmp_path / "rep", training=[("nsm", train)])
    names = {p.name for p in out.files}
    assert {"table2.md", "table2.tex", "table2.csv", "terminations.md", "terminations.csv", "training.md",
            "training.tex", "training.csv", "report.md", "advancement_hist.png", "success_vs_blocks.png",
            "power_traces.png"} <= names
    report = (tmp_path / "rep" / "report.md").read_text()
    assert ("Table II" in report and "Table I: training energy" in report
            and "![power_traces](power_traces.png)" in report)


def test_the_events_an_agent_records_make_a_table_per_configuration(tmp_path):
    """Rows whose agent_record lists events get a supervision table: mean events per episode, one
    row per agent run; an agent that records no events adds no such table."""
    def with_events(i, success, kinds):
        return {**row(i, success, 14 if success else 7), "agent_record": {"events": [{"event": k} for k in kinds]}}

    write(tmp_path / "res" / "nsm_hanoi3.jsonl", "nsm", "hanoi3",
          [with_events(0, True, ["stall", "stall"]), with_events(1, False, ["recover", "stall"])], episodes=4)
    write(tmp_path / "res" / "random_hanoi3.jsonl", "random", "hanoi3", [row(0, False, 0)])
    out = write_report([tmp_path / "res"], tmp_path / "rep", plots=False)
    table = (tmp_path / "rep" / "supervision.md").read_text()
    assert "| nsm | hanoi3 | dev | 2 of 4 | 50.0 | 75.0 | 0.50 | 1.50 |" in table, table
    assert "| recover | stall |" in table and "random" not in table
    assert any(p.name == "supervision.csv" for p in out.files)
    write(tmp_path / "plain" / "random_hanoi3.jsonl", "random", "hanoi3", [row(0, False, 0)])
    plain = write_report([tmp_path / "plain"], tmp_path / "rep2", plots=False)
    assert not any(p.name == "supervision.md" for p in plain.files)


def test_table_one_units_show_small_figures():
    from hanoi_env.benchmark.report.training import _fig_cell, _fmt_duration

    assert [_fmt_duration(s) for s in (36, 407, 2040, 7500)] == ["36s", "6m 47s", "34m", "2h 5m"]
    assert _fig_cell({"value": 279.0}, 1e-6, 3) == "0.00028"  # 279 J in MJ, not 0.000
    assert _fig_cell({"value": 2.8e6}, 1e-6, 3) == "2.800" and _fig_cell({"value": 0.0}, 1e-6, 3) == "0.000"


def test_a_note_that_holds_for_many_cells_is_said_once_naming_them(tmp_path):
    for agent in ("nsm", "random"):
        for setting in ("move", "hanoi3"):
            write(tmp_path / f"{agent}_{setting}.jsonl", agent, setting,
                  [row(i, True, 14, e=energy(100.0, 10.0)) for i in range(2)])
    md = to_markdown(table2(load_groups([tmp_path]))[0])
    assert md.count("GPU power unavailable") == 1
    assert "GPU power unavailable (no gpu device measured here): nsm on move, hanoi3; random on move, hanoi3" in md
