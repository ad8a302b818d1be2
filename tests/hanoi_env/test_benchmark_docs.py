"""The harness's user guide (README.md, packages/hanoi-env/README.md, docs/formats/) says what happens
(issue point 12): its example agent runs, its shown output is the real output, its links exist."""

import re
from pathlib import Path

import pytest

from hanoi_env.benchmark.cli import build_parser, main
from hanoi_env.benchmark.results import read_results

ROOT = Path(__file__).resolve().parents[2]
PACKAGE_README = ROOT / "packages" / "hanoi-env" / "README.md"


def code_blocks(path: Path, lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", path.read_text(), re.S)


def test_the_example_agent_of_the_readme_runs(tmp_path, monkeypatch):
    (example,) = [b for b in code_blocks(PACKAGE_README, "python") if "def act(self, observation)" in b]
    code = [ln for ln in example.splitlines() if ln.strip() and not ln.strip().startswith('"""')]
    assert len(code) <= 10  # a ten-line agent
    (tmp_path / "my_agents.py").write_text(example)
    monkeypatch.syspath_prepend(str(tmp_path))
    cls = re.search(r"^class (\w+)", example, re.M)[1]
    out = tmp_path / "r"
    assert main(["run", "--agent", f"my_agents:{cls}", "--setting", "move", "--episodes", "1", "--out", str(out),
                 "--camera-size", "64", "--no-progress-limit", "20", "--no-progress", "--no-energy"]) == 0
    (row,) = read_results(out / f"my_agents-{cls}_move.jsonl").episodes
    assert row["termination"] == "no_progress" and row["steps"] == 20
    readme = PACKAGE_README.read_text()
    assert f"--agent my_agents:{cls}" in readme and '[project.entry-points."hanoi_env.agents"]' in readme


def test_the_readme_shows_the_real_settings_output(capsys):
    assert main(["settings"]) == 0
    real = capsys.readouterr().out.splitlines()
    (shown,) = [b for b in code_blocks(PACKAGE_README, "text") if "$ hanoi-bench settings" in b]
    lines = shown.split("$ hanoi-bench settings\n", 1)[1].splitlines()
    assert lines == real[: len(lines)] and len(lines) == 7  # the unperturbed settings and the perturbed family


def test_the_guide_covers_the_protocol_formats_and_the_two_no_progress_options():
    readme, root = PACKAGE_README.read_text(), (ROOT / "README.md").read_text()
    for word in ("reset(observation, info)", "`cameras`", "`privileged`", "`planner_guided`", "`availability()`",
                 "$ hanoi-bench run", "$ hanoi-bench report", "$ hanoi-bench plans", "--no-bars",
                 "--no-progress-limit STEPS"):
        assert word in readme, word
    for name in ("results.md", "plans.md", "summary.md"):
        assert (ROOT / "docs" / "formats" / name).exists()
        assert f"docs/formats/{name}" in readme and f"docs/formats/{name}" in root
    assert "Plug in your own agent through the Gymnasium API" not in root
    assert "hanoi_env.agents" in root


def test_no_bars_is_not_the_no_progress_rule(tmp_path, capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert ("--no-bars, --no-progress no progress bars" in text
            and "--no-progress-limit STEPS the no-progress rule" in text)
    args = build_parser().parse_args(["run", "--agent", "a", "--setting", "move", "--no-progress"])
    assert args.no_bars and args.no_progress_limit is None  # the old name of --no-bars still works
