"""hanoi-bench results files: header, streaming, partial lines, resume checks, versions."""

import json

import pytest

from hanoi_env.benchmark.errors import (
    ResultsExistError,
    ResultsFormatError,
    ResultsVersionError,
    ResumeMismatchError,
)
from hanoi_env.benchmark.protocols import get_protocol
from hanoi_env.benchmark.results import FORMAT, VERSION, ResultsWriter, make_header, read_results
from hanoi_env.benchmark.settings import episode_specs


def header(setting="hanoi3", episodes=3, seed=0, agent="random"):
    specs = episode_specs(setting, "tower", episodes, seed)
    return make_header(
        agent={"name": agent, "target": f"x:{agent}", "options": {}, "distribution": "x 1", "label": agent,
               "privileged": False, "cameras": [], "planner_guided": False},
        setting={"name": setting, "start": "tower"}, key=setting, env={"obs_mode": "rgb"},
        limits={"max_steps": None, "max_seconds": None}, base_seed=seed, specs=specs,
        protocol=get_protocol("paper").to_dict(),
    )


def row(i, seed=None, success=False):
    return {"type": "episode", "episode": i, "seed": i if seed is None else seed, "success": success,
            "subtasks_completed": 2, "subtasks_total": 14, "advancement": 2 / 14, "termination": "no_progress",
            "steps": 750, "wall_time_s": 3.0}


def test_header_records_format_seeds_and_versions(tmp_path):
    h = header(episodes=4, seed=10)
    assert h["format"] == FORMAT and h["version"] == VERSION and h["hanoi_env_version"]
    assert h["seeds"] == [10, 11, 12, 13] and h["episodes"] == 4 and len(h["specs_sha256"]) == 16
    with ResultsWriter(tmp_path / "r.jsonl", h) as w:
        w.write(row(1, seed=11))
        w.write(row(0, seed=10))
    rf = read_results(tmp_path / "r.jsonl")
    assert [r["episode"] for r in rf.episodes] == [0, 1]  # sorted by index
    assert rf.header["seeds"] == [10, 11, 12, 13] and not rf.complete


def test_existing_file_needs_resume_or_overwrite(tmp_path):
    p = tmp_path / "r.jsonl"
    ResultsWriter(p, header()).close()
    with pytest.raises(ResultsExistError, match="--resume"):
        ResultsWriter(p, header())
    w = ResultsWriter(p, header(), overwrite=True)
    assert w.done == set()
    w.close()


def test_resume_skips_done_and_drops_a_partial_last_line(tmp_path):
    p = tmp_path / "r.jsonl"
    with ResultsWriter(p, header()) as w:
        w.write(row(0))
        w.write(row(2))
    with open(p, "a") as f:
        f.write('{"type":"episode","episode":1,"se')  # killed mid-line
    rf = read_results(p)
    assert rf.dropped_partial_line and rf.done == {0, 2}
    with ResultsWriter(p, header(), resume=True) as w:
        assert w.done == {0, 2}
        w.write(row(1))
    rf = read_results(p)
    assert [r["episode"] for r in rf.episodes] == [0, 1, 2] and not rf.dropped_partial_line and rf.complete


def test_resume_rejects_another_setting_agent_or_seeds(tmp_path):
    p = tmp_path / "r.jsonl"
    ResultsWriter(p, header()).close()
    for other, what in ((header(setting="hanoi4"), "setting"), (header(agent="scripted"), "agent"),
                        (header(seed=5), "seeds"), (header(episodes=5), "episodes")):
        with pytest.raises(ResumeMismatchError, match=what):
            ResultsWriter(p, other, resume=True)


def test_resume_rejects_another_format_version(tmp_path):
    p = tmp_path / "r.jsonl"
    old = header() | {"version": 0, "hanoi_env_version": "0.0.1"}
    p.write_text(json.dumps(old) + "\n")
    with pytest.raises(ResultsVersionError, match=r"version 0 .*0\.0\.1"):
        ResultsWriter(p, header(), resume=True)
    with pytest.raises(ResultsVersionError):
        read_results(p)


def test_resume_rejects_another_hanoi_env_version(tmp_path):
    p = tmp_path / "r.jsonl"
    p.write_text(json.dumps(header() | {"hanoi_env_version": "0.0.9"}) + "\n")
    with pytest.raises(ResumeMismatchError, match="hanoi_env_version"):
        ResultsWriter(p, header(), resume=True)


def test_reader_rejects_broken_files(tmp_path):
    p = tmp_path / "x.jsonl"
    p.write_text('{"format": "something-else"}\n')
    with pytest.raises(ResultsFormatError, match="not a hanoi-bench-results file"):
        read_results(p)
    p.write_text(json.dumps(header()) + "\n" + json.dumps(row(0)) + "\n" + json.dumps(row(0)) + "\n")
    with pytest.raises(ResultsFormatError, match="recorded twice"):
        read_results(p)
    p.write_text(json.dumps(header()) + "\n" + json.dumps(row(1, seed=99)) + "\n")
    with pytest.raises(ResultsFormatError, match="seed"):
        read_results(p)
    p.write_text(json.dumps(header()) + "\nnot json\n" + json.dumps(row(0)) + "\n")
    with pytest.raises(ResultsFormatError, match=":2: not valid JSON"):
        read_results(p)
    p.write_text("")
    with pytest.raises(ResultsFormatError, match="empty"):
        read_results(p)


def test_rows_are_on_disk_as_soon_as_written(tmp_path):
    p = tmp_path / "r.jsonl"
    w = ResultsWriter(p, header())
    w.write(row(0))
    assert read_results(p).done == {0}  # before close
    w.close()
    with pytest.raises(ValueError, match="NaN"):
        ResultsWriter(p, header(), resume=True).write(row(1) | {"wall_time_s": float("nan")})
