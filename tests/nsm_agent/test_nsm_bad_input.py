"""nsm-agent on bad input: one line, exit code 2, nothing lost; damaged models name their file."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import nsm_hanoi_world as world
import pytest

from nsm_agent.cli import main
from nsm_agent.model import ModelError, NSMModel, default_model_dir
from nsm_agent.model_files import LibraryVersionWarning, check_versions
from nsm_agent.symbolic.pddl_io import PDDLError
from nsm_agent.symbolic.planners import installed_planners, plan

SHIPPED = default_model_dir()


@pytest.fixture
def files(tmp_path: Path, learned_dir: Path) -> dict[str, Path]:
    """A file, a folder, state and goal files, and the fixture's learned domain."""
    a_file = tmp_path / "a_file.txt"
    a_file.write_text("x")
    (tmp_path / "a_dir").mkdir()
    return {"file": a_file, "dir": tmp_path / "a_dir", "domain": learned_dir,
            "state": world.write({"objects": world.tower_objects(3, 0)}, tmp_path / "start.json"),
            "goal": world.write({"objects": world.tower_objects(3, 1)}, tmp_path / "goal.json")}


# (arguments, text the error names); {file} is a file, {dir} a folder
CASES = [
    (["learn-domain", "--graph", "{state}", "--out", "{file}"], "is a file; give a folder"),
    (["learn-domain", "--graph", "{state}", "--out", "{file}/m"], "is a file, not a folder"),
    (["train", "--dataset", "{dir}", "--out", "{file}"], "is a file; give a folder"),
    (["ground", "--model", "{domain}", "--state", "{state}", "--goal", "{goal}", "--out", "{file}/x"],
     "is a file, not a folder"),
    (["ground", "--model", "{domain}", "--state", "{state}", "--out", "{dir}"], "is a folder; give a file name"),
    (["plan-queries", "--queries", "{dir}", "--out", "{file}/x"], "is a file, not a folder"),
    (["plan-queries", "--queries", "{dir}", "--out", "{dir}"], "is a folder; give a file name"),
    (["plan", "--domain", "{domain}/domain.pddl", "--problem", ""], "--problem: expected a path, got an empty string"),
    (["plan", "--domain", "{domain}/domain.pddl", "--problem", "{dir}"], "is a folder, not a PDDL file"),
    (["learn-domain", "--graph", "{state}"], "the following arguments are required: --out"),
    (["plan", "--bogus"], "the following arguments are required"),
]


@pytest.mark.parametrize(("args", "message"), CASES)
def test_bad_input_is_one_line_and_exit_code_2(files, args, message, capsys) -> None:
    argv = [a.format(**files) for a in args]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert message in err
    assert len(err.strip().splitlines()) == 1, err
    assert files["file"].read_text() == "x"  # never overwritten


def test_learn_domain_into_a_file_fails_before_the_search(files, nsm_file, capsys) -> None:
    # the check runs first: a search of minutes is never lost to a bad --out
    assert main(["learn-domain", "--graph", str(nsm_file), "--out", str(files["file"]),
                 "--time-limit", "0.001"]) == 2
    assert "is a file" in capsys.readouterr().err


def test_ground_without_goal_writes_out(files, capsys) -> None:
    out = files["dir"] / "state_facts.txt"
    assert main(["ground", "--model", str(files["domain"]), "--state", str(files["state"]), "--out", str(out)]) == 0
    facts = out.read_text().splitlines()
    assert len(facts) > 3 and all(f.startswith("(") for f in facts)
    assert capsys.readouterr().out == ""


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_ground_refuses_a_non_finite_position(files, bad, capsys) -> None:
    state = json.loads(files["state"].read_text())
    name = next(n for n, o in state["objects"].items() if o["kind"] == "block")
    state["objects"][name]["position"][0] = bad
    path = files["dir"] / "bad_state.json"
    path.write_text(json.dumps(state))  # json writes NaN / Infinity, which json reads back
    assert main(["ground", "--model", str(files["domain"]), "--state", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"object {name!r}" in err and "finite" in err


def _problem(learned_dir: Path, tmp_path: Path) -> str:
    state = world.write({"objects": world.tower_objects(3, 0)}, tmp_path / "s.json")
    goal = world.write({"objects": world.tower_objects(3, 1)}, tmp_path / "g.json")
    problem = tmp_path / "p.pddl"
    assert main(["ground", "--model", str(learned_dir), "--state", str(state), "--goal", str(goal),
                 "--out", str(problem)]) == 0
    return problem.read_text()


def _goal_atom(problem: str) -> str:
    goal = problem[problem.index("(:goal"):]
    start = goal.index("(", goal.index("(and") + 1)
    return goal[start:goal.index(")", start) + 1]


@pytest.mark.parametrize("planner", ["pyperplan", "fast-downward"])
@pytest.mark.parametrize(("edit", "message"), [
    ("object", "uses undeclared object 'ghost'"),
    ("predicate", "predicate 'nosuch' is not declared"),
    ("arity", "arguments;"),
    ("domain", "the problem is for domain 'other'"),
])
def test_pddl_naming_errors_are_input_errors_for_every_planner(learned_dir, tmp_path, planner, edit, message) -> None:
    if planner not in installed_planners():
        pytest.skip(f"{planner} is not installed")
    problem = _problem(learned_dir, tmp_path)
    atom = _goal_atom(problem)
    pred, *args = atom.strip("()").split()
    broken = {
        "object": problem.replace(atom, f"({pred} ghost {' '.join(args[1:])})".replace(" )", ")"), 1),
        "predicate": problem.replace(atom, f"(nosuch {' '.join(args)})", 1),
        "arity": problem.replace(atom, f"({pred} {' '.join(args)} {args[0]})", 1),
        "domain": problem.replace(f"(:domain {_domain_name(problem)})", "(:domain other)"),
    }[edit]
    assert broken != problem
    with pytest.raises(PDDLError, match=message):
        plan(learned_dir / "domain.pddl", broken, planner=planner, timeout=30)


def _domain_name(problem: str) -> str:
    start = problem.index("(:domain") + len("(:domain")
    return problem[start:problem.index(")", start)].strip()


def test_a_binary_problem_file_is_named(learned_dir, tmp_path) -> None:
    binary = tmp_path / "p.pddl"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe\x00")
    with pytest.raises(PDDLError, match=r"p\.pddl is not a text file"):
        plan(learned_dir / "domain.pddl", binary, planner="pyperplan", timeout=30)


# -- damaged models ------------------------------------------------------------------------------

@pytest.fixture
def model_copy(tmp_path: Path) -> Path:
    if not (SHIPPED / "manifest.json").is_file():
        pytest.skip("no shipped model in this checkout (make train)")
    return Path(shutil.copytree(SHIPPED, tmp_path / "model"))


@pytest.mark.parametrize("relative", [
    "perception/perception.joblib", "skills/terminations.joblib", "skills/grasp.safetensors",
    "domain/domain.json", "domain/grounding.json", "perception/perception.json", "skills/skills.json",
    "areas.json",
])
@pytest.mark.parametrize("damage", ["truncate", "garbage"])
def test_a_damaged_model_file_is_named(model_copy, relative, damage) -> None:
    path = model_copy / relative
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2] if damage == "truncate" else bytes(range(256)) * 4)
    with pytest.raises(ModelError, match=rf"{path.name}.*(cannot be read|not an|expected)"):
        NSMModel.load(model_copy)


def test_a_damaged_model_through_the_cli_is_exit_code_2(model_copy, files, capsys) -> None:
    (model_copy / "domain" / "domain.json").write_text('{"predicates": 3')
    assert main(["ground", "--model", str(model_copy / "domain"), "--state", str(files["state"])]) == 2
    err = capsys.readouterr().err
    assert "domain.json: cannot be read" in err and len(err.strip().splitlines()) == 1


def _with_versions(model_copy: Path, **versions: str) -> None:
    manifest = json.loads((model_copy / "manifest.json").read_text())
    manifest["versions"].update(versions)
    (model_copy / "manifest.json").write_text(json.dumps(manifest))


def test_another_major_library_version_is_refused(model_copy) -> None:
    _with_versions(model_copy, **{"scikit-learn": "0.20.0"})
    with pytest.raises(ModelError, match=r"scikit-learn 0\.20\.0 \(installed: .*another major version"):
        NSMModel.load(model_copy)


def test_another_minor_library_version_warns_once_and_loads() -> None:
    from importlib import metadata

    have = metadata.version("numpy").split(".")
    other = f"{have[0]}.{int(have[1]) + 1}.0"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        differences = check_versions({"numpy": other, "torch": None}, Path("manifest.json"))
    assert differences == [f"numpy {other} (installed: {metadata.version('numpy')})"]
    assert [w.category for w in caught] == [LibraryVersionWarning]


def test_another_major_numpy_or_torch_only_warns() -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        differences = check_versions({"numpy": "0.9.0", "torch": "0.4.0"}, Path("manifest.json"))
    assert [d.split()[0] for d in differences] == ["torch", "numpy"]
    assert [w.category for w in caught] == [LibraryVersionWarning]


def test_the_shipped_model_passes_the_version_check() -> None:
    from importlib import metadata

    if not (SHIPPED / "manifest.json").is_file():
        pytest.skip("no shipped model in this checkout")
    recorded = json.loads((SHIPPED / "manifest.json").read_text())["versions"]
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        differences = check_versions(recorded, SHIPPED / "manifest.json")  # no major difference here
    for entry in differences:  # a warning only for a library whose installed minor version differs
        name = entry.split()[0]
        assert recorded[name].split(".")[:2] != metadata.version(name).split(".")[:2]


def test_an_empty_pddl_path_through_the_api(learned_dir) -> None:
    with pytest.raises(PDDLError, match="empty PDDL file path"):
        plan(learned_dir / "domain.pddl", "", planner="pyperplan", timeout=30)
