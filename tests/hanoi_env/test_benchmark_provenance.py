"""hanoi-bench: test seeds, what reset info agents get, dotted agent options, labels and provenance."""

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest

from hanoi_env.benchmark.agents import PUBLIC_INFO_KEYS, agent_reset_info
from hanoi_env.benchmark.cli import _agent_options, main
from hanoi_env.benchmark.errors import ProvenanceMismatchError, UsageError
from hanoi_env.benchmark.report import load_groups, summary_doc, table2, terminations_markdown
from hanoi_env.benchmark.report.tables import to_markdown
from hanoi_env.benchmark.results import header_differences, read_results
from hanoi_env.benchmark.run import provenance
from hanoi_env.benchmark.run.energy import open_energy
from hanoi_env.benchmark.run.session import RunOptions, prepare_run, results_path, run_benchmark
from hanoi_env.benchmark.settings import SEED_SETS, episode_specs

QUICK = ["--no-bars", "--no-energy", "--max-steps", "2"]
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(autouse=True)
def _fresh_provenance_cache():
    provenance._CACHE.clear()
    provenance._CODE_CACHE.clear()
    yield
    provenance._CACHE.clear()
    provenance._CODE_CACHE.clear()


def run(*args: Any) -> int:
    return main(["run", *map(str, args), *QUICK])


class InfoProbe:
    """Non-privileged, no cameras: records the reset info it is given."""

    cameras: tuple[str, ...] = ()
    infos: ClassVar[list] = []

    def reset(self, observation, info):
        type(self).infos.append(dict(info))

    def act(self, observation):
        return np.zeros(7, np.float32)


class PrivilegedInfoProbe(InfoProbe):
    privileged = True
    infos: ClassVar[list] = []


class OptionsAgent(InfoProbe):
    """Takes any keyword option (dotted ones included) and records them."""

    given: ClassVar[list] = []

    def __init__(self, **options):
        OptionsAgent.given.append(options)


class StrictAgent(InfoProbe):
    """Rejects unknown options, listing the valid keys over several lines."""

    def __init__(self, **options):
        valid = ["seed", "recovery.max_recoveries"]
        unknown = sorted(set(options) - set(valid))
        if unknown:
            raise ValueError(f"unknown option(s) {unknown}\nvalid keys:\n  " + "\n  ".join(valid))


class ConfiguredAgent(InfoProbe):
    """Exposes agent_config and model_digest (the NSM agent's provenance attributes)."""

    DIGEST: ClassVar[str] = "model-a"

    def __init__(self, depth: int = 2) -> None:
        self.agent_config = {"depth": depth, "recovery": {"max_recoveries": 3}}
        self.model_digest = ConfiguredAgent.DIGEST


class DriftingAgent(InfoProbe):
    """Every build reports another model digest (a worker that loaded other files)."""

    builds: ClassVar[int] = 0

    def __init__(self) -> None:
        DriftingAgent.builds += 1
        self.model_digest = f"model-{DriftingAgent.builds}"


# -- 1. seed sets -------------------------------------------------------------------------------


def test_dev_seeds_are_unchanged_and_test_seeds_are_a_reserved_block():
    dev = episode_specs("hanoi3", "random", 4, 7)
    assert [s.seed for s in dev] == [7, 8, 9, 10]  # today's seeds: base + i
    assert dev == episode_specs("hanoi3", "random", 4, 7, seed_set="dev")
    test = episode_specs("hanoi3", "random", 4, 7, seed_set="test")
    assert [s.seed for s in test] == [SEED_SETS["test"] + 7 + i for i in range(4)] == [1_000_007, 1_000_008,
                                                                                        1_000_009, 1_000_010]
    with pytest.raises(UsageError, match="choose from dev, test"):
        episode_specs("move", seed_set="holdout")
    with pytest.raises(UsageError, match="dev seeds must stay below 1,000,000"):
        episode_specs("move", episodes=2, base_seed=999_999)


def test_seed_set_is_recorded_checked_on_resume_and_named_in_reports(tmp_path, capsys):
    out = tmp_path / "r"
    common = ["--agent", "random", "--setting", "move", "--episodes", 2, "--out", out]
    assert run(*common) == 0
    assert run(*common, "--seed-set", "test") == 0
    dev, test = read_results(out / "random_move.jsonl"), read_results(out / "random_move_test.jsonl")
    assert dev.header["seed_set"] == "dev" and dev.header["seeds"] == [0, 1]
    assert test.header["seed_set"] == "test" and [r["seed"] for r in test.episodes] == [1_000_000, 1_000_001]
    # --resume checks the seed set; a header written before seed sets reads as dev
    assert header_differences(dev.header, {**dev.header, "seed_set": "test"}) == [
        'seed_set: file "dev" vs this run "test"']
    assert header_differences({k: v for k, v in dev.header.items() if k != "seed_set"}, dev.header) == []
    shutil.copy(out / "random_move.jsonl", out / "random_move_test.jsonl")
    capsys.readouterr()
    assert run(*common, "--seed-set", "test", "--resume") == 2
    assert 'seed_set: file "dev" vs this run "test"' in capsys.readouterr().err
    # report: every row names its seed set
    (out / "random_move_test.jsonl").unlink()
    assert run(*common, "--seed-set", "test") == 0
    groups = load_groups([out])
    assert [(g.task_group, g.seed_set) for g in groups] == [("move", "dev"), ("move@test", "test")]
    table, records = table2(groups)
    md = to_markdown(table)
    assert "| Individual Move | Episodes | 2 |" in md and "| Individual Move (test seeds) | Episodes | 2 |" in md
    assert "rows titled (test seeds) are on the test seeds" in md
    assert {r["seed_set"] for r in records} == {"dev", "test"}
    terms, _ = terminations_markdown(groups)
    assert "| random | move | test | 2 |" in terms and "| Seeds |" in terms
    doc = summary_doc(groups)
    assert [(t["task_group"], t["seed_set"]) for t in doc["per_task"]] == [("move", "dev"), ("move@test", "test")]
    assert set(doc["per_group"]) == {"move", "move@test"}


def test_reproduce_takes_the_seed_set(tmp_path, capsys):
    md = tmp_path / "RESULTS.md"
    assert main(["reproduce", "--out", str(md), "--results", str(tmp_path / "res"), "--agents", "scripted",
                 "--setting", "move", "--episodes", "1", "--seed-set", "test", "--no-energy", "--no-bars"]) == 0
    assert read_results(tmp_path / "res" / "scripted_move_test.jsonl").header["seed_set"] == "test"
    text = md.read_text()
    assert "test seeds 1000000..1000000" in text and "| Individual Move (test seeds) | Episodes | 1 |" in text
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "--help"])
    assert exc.value.code == 0 and "--allow-mixed" in capsys.readouterr().out


# -- 2. reset info --------------------------------------------------------------------------------


def test_agents_get_the_task_statement_and_only_privileged_ones_the_start():
    info = {"task": "hanoi", "prompt": "p", "blocks": [{"id": 1}], "goal": {"right": [1]},
            "initial": {"left": [1]}, "extra": 1}
    assert agent_reset_info(info, 5, privileged=False) == {
        "task": "hanoi", "prompt": "p", "blocks": [{"id": 1}], "goal": {"right": [1]}, "episode_seed": 5}
    assert agent_reset_info(info, 5, privileged=True) == {**info, "episode_seed": 5}
    assert set(PUBLIC_INFO_KEYS) == {"task", "prompt", "blocks", "goal"}


def test_a_non_privileged_agent_is_not_given_the_initial_configuration(tmp_path):
    InfoProbe.infos, PrivilegedInfoProbe.infos = [], []
    common = ["--setting", "hanoi3", "--episodes", 1, "--out", tmp_path]
    assert run("--agent", f"{__name__}:InfoProbe", *common) == 0
    assert run("--agent", f"{__name__}:PrivilegedInfoProbe", *common) == 0
    (plain,), (privileged,) = InfoProbe.infos, PrivilegedInfoProbe.infos
    assert set(plain) == {"task", "prompt", "blocks", "goal", "episode_seed"} and "initial" not in plain
    assert privileged["initial"] == episode_specs("hanoi3", "tower", 1)[0].initial
    assert plain["goal"] == privileged["goal"] and plain["blocks"] == privileged["blocks"]


# -- 3. dotted agent options ----------------------------------------------------------------------


def test_dotted_agent_options_are_passed_as_they_are(tmp_path):
    assert _agent_options(["recovery.max_recoveries=0", "a.b.c=x", "seed=3"]) == {
        "recovery.max_recoveries": 0, "a.b.c": "x", "seed": 3}
    for bad in ("a..b=1", "1a.b=2", ".a=1", "a.=1", "a-b=1"):
        with pytest.raises(UsageError, match="dotted identifiers"):
            _agent_options([bad])
    OptionsAgent.given = []
    assert run("--agent", f"{__name__}:OptionsAgent", "--agent-opt", "recovery.max_recoveries=0",
               "--setting", "move", "--episodes", 1, "--out", tmp_path) == 0
    assert OptionsAgent.given[-1] == {"recovery.max_recoveries": 0}
    (path,) = tmp_path.glob("*OptionsAgent_move.jsonl")
    assert read_results(path).header["agent"]["options"] == {"recovery.max_recoveries": 0}


def test_an_agent_rejecting_an_option_shows_its_message_on_one_line(tmp_path, capsys):
    assert run("--agent", f"{__name__}:StrictAgent", "--agent-opt", "recovery.max_recovery=0",
               "--setting", "move", "--episodes", 1, "--out", tmp_path) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "cannot build agent" in err and "unknown option(s) ['recovery.max_recovery']" in err
    assert "valid keys: seed recovery.max_recoveries" in err
    assert not list(tmp_path.glob("*.jsonl"))


# -- 4. provenance and labels ---------------------------------------------------------------------


def test_the_header_records_code_commit_config_and_model_digest(tmp_path):
    assert run("--agent", f"{__name__}:ConfiguredAgent", "--agent-opt", "depth=4", "--setting", "move",
               "--episodes", 2, "--out", tmp_path) == 0
    (path,) = tmp_path.glob("*ConfiguredAgent_move.jsonl")
    rf = read_results(path)
    h = rf.header
    assert h["agent_config"] == {"depth": 4, "recovery": {"max_recoveries": 3}}
    assert h["model_digest"] == "model-a"
    code = h["agent_code"]
    head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    assert code["package"] == __name__.split(".")[0] and Path(__file__).is_relative_to(code["path"])
    assert code["commit"] == head and isinstance(code["dirty"], bool) and code["tree"]
    digest = provenance.provenance_digest(h)
    assert {r["provenance_sha256"] for r in rf.episodes} == {digest}
    (segment,) = rf.segments
    assert segment["provenance"]["sha256"] == digest and segment["provenance"]["model_digest"] == "model-a"


def test_code_outside_a_checkout_or_without_git_has_no_commit(tmp_path, monkeypatch):
    (tmp_path / "loose_agent_mod.py").write_text("class A:\n    pass\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    doc = provenance.code_provenance("loose_agent_mod:A")
    assert doc["path"] == str(tmp_path.resolve()) and doc["commit"] is None and doc["dirty"] is None

    def no_git(*args, **kwargs):
        raise FileNotFoundError("git")

    monkeypatch.setattr(provenance.subprocess, "run", no_git)
    doc = provenance.code_provenance(f"{__name__}:ConfiguredAgent")
    assert doc["commit"] is None and doc["tree"] is None and doc["dirty"] is None


def test_bad_provenance_attributes_are_typed_errors():
    class Bad(InfoProbe):
        agent_config: ClassVar[list] = ["not", "a", "mapping"]

    class NotJson(InfoProbe):
        agent_config: ClassVar[dict] = {"f": object()}

    class BadDigest(InfoProbe):
        model_digest = 3

    for cls, match in ((Bad, "must be a mapping"), (NotJson, "not JSON-serialisable"), (BadDigest, "must be a string")):
        with pytest.raises(Exception, match=match) as exc:
            provenance.built_provenance(cls(), "x")
        assert type(exc.value).__name__ == "AgentProtocolError"


def test_resume_refuses_another_model_or_config_unless_mixed_is_allowed(tmp_path, capsys, monkeypatch):
    out = tmp_path / "r"
    common = ["--agent", f"{__name__}:ConfiguredAgent", "--setting", "move", "--out", out]
    assert run(*common, "--episodes", 2) == 0
    monkeypatch.setattr(ConfiguredAgent, "DIGEST", "model-b")
    provenance._CACHE.clear()  # a new invocation
    capsys.readouterr()
    assert run(*common, "--episodes", 3, "--resume") == 2
    err = capsys.readouterr().err
    assert 'model_digest: file "model-a" vs this run "model-b"' in err and "--allow-mixed" in err
    with pytest.raises(UsageError, match="only goes with --resume"):
        RunOptions(agent="random", setting="move", allow_mixed=True)
    assert run(*common, "--episodes", 3, "--resume", "--allow-mixed") == 0
    (path,) = out.glob("*ConfiguredAgent_move.jsonl")
    rf = read_results(path)
    assert rf.header["model_digest"] == "model-a"  # the header keeps the file's first provenance
    assert [s["provenance"]["model_digest"] for s in rf.segments] == ["model-a", "model-b"]
    digests = [r["provenance_sha256"] for r in rf.episodes]
    assert digests[0] == digests[1] != digests[2]
    (group,) = load_groups([path])
    note = group.provenance_note()
    assert note is not None and "mixed" in note and "episodes 0-1: " in note and "episodes 2: " in note
    assert "model model-a" in note and "model model-b" in note
    assert note in to_markdown(table2([group])[0])
    assert summary_doc([group])["per_task"][0]["provenance_note"] == note


def test_a_worker_that_built_another_agent_stops_the_run(tmp_path):
    DriftingAgent.builds = 0
    prep = prepare_run(RunOptions(agent=f"{__name__}:DriftingAgent", setting="move", episodes=2, out=tmp_path,
                                  max_steps=2, progress=False))
    assert prep.provenance["model_digest"] == "model-1"

    with open_energy(False) as session, pytest.raises(ProvenanceMismatchError, match="not as this run's"):
        run_benchmark(prep, session)
    assert not prep.path.exists()  # the mismatched episode was not written (and nothing else ran)


def test_an_old_file_without_provenance_resumes_and_the_committed_results_still_report(tmp_path, capsys):
    src = REPO / "docs/results/random_move.jsonl"
    header = json.loads(src.read_text().splitlines()[0])
    assert header["version"] == 2 and "seed_set" not in header and "agent_code" not in header
    out = tmp_path / "r"
    out.mkdir()
    shutil.copy(src, out / "random_move.jsonl")
    assert main(["run", "--agent", "random", "--setting", "move", "--episodes", str(header["episodes"]),
                 "--out", str(out), "--resume", "--no-bars", "--no-energy", "--idle-seconds", "0"]) == 0
    assert "50 episodes (0 new)" in capsys.readouterr().err
    groups = load_groups([REPO / "docs/results"])
    dev = [g for g in groups if g.seed_set == "dev"]  # the files written before provenance and seed sets
    assert dev and all(g.provenance_note() is None for g in groups)
    assert all(g.seed_set in ("dev", "test") for g in groups)
    assert main(["report", str(REPO / "docs/results"), "--out", str(tmp_path / "rep"), "--no-plots"]) == 0


def test_labels_name_files_headers_and_report_columns(tmp_path, capsys):
    common = ["--agent", "random", "--setting", "move", "--episodes", 1, "--out", tmp_path]
    assert run(*common, "--label", "full") == 0
    assert run(*common, "--label", "no recovery") == 0
    assert run(*common) == 0
    assert results_path(tmp_path, "random", "move", label="full") == tmp_path / "random-full_move.jsonl"
    names = sorted(p.name for p in tmp_path.glob("*.jsonl"))
    assert names == ["random-full_move.jsonl", "random-no-recovery_move.jsonl", "random_move.jsonl"]
    assert read_results(tmp_path / "random-no-recovery_move.jsonl").header["run_label"] == "no recovery"
    assert read_results(tmp_path / "random_move.jsonl").header["run_label"] is None
    groups = load_groups([tmp_path])
    assert sorted(g.label for g in groups) == ["random", "random [full]", "random [no recovery]"]
    assert {t["run_label"] for t in summary_doc(groups)["per_task"]} == {None, "full", "no recovery"}
    capsys.readouterr()
    assert run(*common, "--label", "\n") == 2
    assert "--label must be one line" in capsys.readouterr().err


def test_uncommitted_changes_are_recorded_but_do_not_make_another_build():
    run_doc = {"agent_code": {"commit": "c1", "tree": "t1", "dirty": False, "diff_sha256": None},
               "agent_config": {"a": 1}, "model_digest": "m"}
    edited = {**run_doc, "agent_code": {**run_doc["agent_code"], "commit": "c2", "dirty": True, "diff_sha256": "d"}}
    assert provenance.provenance_digest(edited) == provenance.provenance_digest(run_doc)
    assert provenance.provenance_differences(run_doc, edited) == []  # a resume across edits or other commits
    assert provenance.describe_provenance(edited) == "code c2 (dirty), model m, config " + \
        provenance.describe_provenance(run_doc).rsplit(" ", 1)[1]
    other = {**run_doc, "agent_code": {**run_doc["agent_code"], "tree": "t2"}}
    assert provenance.provenance_differences(run_doc, other) == ['agent_code.tree: file "t1" vs this run "t2"']
    no_tree = {**run_doc, "agent_code": {"commit": "c1", "tree": None}}
    assert provenance.provenance_differences(no_tree, {**no_tree, "agent_code": {"commit": "c3", "tree": None}}) == [
        'agent_code.commit: file "c1" vs this run "c3"']
    assert provenance.provenance_differences(run_doc, {**run_doc, "agent_config": {"a": 2, "b": 1}}) == [
        "agent_config: differs in a, b"]
