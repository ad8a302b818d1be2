"""hanoi-bench runs grow: --resume with more --episodes extends a run, --episode-range runs a shard,
and report merges shards and says so (issue point 10)."""

import pytest

from hanoi_env.benchmark.cli import main
from hanoi_env.benchmark.errors import ResultsFormatError
from hanoi_env.benchmark.results import read_results

BASE = ["run", "--agent", "random", "--setting", "move", "--no-progress", "--no-energy", "--no-progress-limit", "20"]


def run(out, *extra):
    return main([*BASE, "--out", str(out), *map(str, extra)])


def outcome(rows):
    return [(r["episode"], r["seed"], r["initial"], r["goal"], r["start"]["sha256"]) for r in rows]


def test_resume_with_more_episodes_extends_the_run(tmp_path, capsys):
    out = tmp_path / "r"
    assert run(out, "--episodes", 2) == 0
    path = out / "random_move.jsonl"
    first = read_results(path)
    assert run(out, "--episodes", 4, "--resume") == 0
    grown = read_results(path)
    assert grown.header["episodes"] == 4 and grown.header["seeds"] == [0, 1, 2, 3] and grown.complete
    assert grown.episodes[:2] == first.episodes  # the finished episodes are kept as they were
    assert [s["episodes"] for s in grown.segments] == [[0, 1], [2, 3]]
    assert grown.segments[1]["extended_from"] == 2
    assert {k: v for k, v in grown.header.items() if k not in ("episodes", "seeds", "specs_sha256")} == \
        {k: v for k, v in first.header.items() if k not in ("episodes", "seeds", "specs_sha256")}
    # the same episodes as a run of 4 from the start
    assert run(tmp_path / "full", "--episodes", 4) == 0
    assert outcome(grown.episodes) == outcome(read_results(tmp_path / "full" / "random_move.jsonl").episodes)
    capsys.readouterr()
    # never shrinks, and another seed or option is still refused
    assert run(out, "--episodes", 3, "--resume") == 2
    assert "never shrinks one: pass --episodes 4" in capsys.readouterr().err
    assert run(out, "--episodes", 6, "--resume", "--seed", 1) == 2
    assert "seeds" in capsys.readouterr().err
    assert main([*BASE[:-1], "30", "--out", str(out), "--episodes", "6", "--resume"]) == 2
    assert "env.no_progress_limit: file 20 vs this run 30" in capsys.readouterr().err
    assert read_results(path).header["episodes"] == 4  # nothing was touched


def test_episode_range_runs_a_shard_and_report_merges_shards(tmp_path, capsys):
    out = tmp_path / "r"
    assert run(out, "--episodes", 4, "--episode-range", "0:2") == 0
    assert run(out, "--episodes", 4, "--episode-range", "2:4") == 0
    a, b = read_results(out / "random_move_ep0-2.jsonl"), read_results(out / "random_move_ep2-4.jsonl")
    assert [r["episode"] for r in a.episodes] == [0, 1] and [r["episode"] for r in b.episodes] == [2, 3]
    assert a.header["episode_range"] == [0, 2] and a.header["seeds"] == [0, 1, 2, 3] and a.complete
    assert run(tmp_path / "full", "--episodes", 4) == 0
    full = read_results(tmp_path / "full" / "random_move.jsonl")
    assert outcome(a.episodes + b.episodes) == outcome(full.episodes)
    capsys.readouterr()
    assert main(["report", str(out), "--out", str(tmp_path / "rep"), "--no-plots"]) == 0
    md = (tmp_path / "rep" / "table2.md").read_text()
    assert "| Individual Move | Episodes | 4 |" in md
    assert ("random on move: merged from 2 results files: random_move_ep0-2.jsonl (episodes 0-1, 2 run), "
            "random_move_ep2-4.jsonl (episodes 2-3, 2 run)") in md
    # one shard alone says what it is
    assert main(["report", str(out / "random_move_ep0-2.jsonl"), "--out", str(tmp_path / "rep1"), "--no-plots"]) == 0
    md = (tmp_path / "rep1" / "table2.md").read_text()
    assert "| Episodes | 2 of 4 |" in md and "one shard of 4 episodes" in md and "shards missing or unfinished" in md
    # a shard resumes as itself
    assert run(out, "--episodes", 4, "--episode-range", "0:2", "--resume") == 0
    assert run(out, "--episodes", 4, "--episode-range", "0:2") == 2
    assert "random_move_ep0-2.jsonl exists" in capsys.readouterr().err


@pytest.mark.parametrize(("text", "message"), [
    ("5:9", "--episode-range 5:9 must satisfy 0 <= A < B <= --episodes (4)"),
    ("3:3", "must satisfy"),
    ("two", "--episode-range expects A:B"),
])
def test_bad_episode_ranges_are_one_line_errors(tmp_path, capsys, text, message):
    assert run(tmp_path, "--episodes", 4, "--episode-range", text) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_a_shard_row_outside_its_range_is_refused(tmp_path):
    out = tmp_path / "r"
    assert run(out, "--episodes", 4, "--episode-range", "2:4") == 0
    path = out / "random_move_ep2-4.jsonl"
    path.write_text(path.read_text().replace('"episode":2,', '"episode":0,').replace('"seed":2,', '"seed":0,'))
    with pytest.raises(ResultsFormatError, match=r"episode index 0 outside 2\.\.3"):
        read_results(path)
