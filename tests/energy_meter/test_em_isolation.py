"""The package stands alone: only psutil and nvidia-ml-py, no sibling packages, lazy extras."""

from __future__ import annotations

import ast
import subprocess
import sys
import tomllib
from pathlib import Path

import energy_meter

PACKAGE_DIR = Path(energy_meter.__file__).parent
SIBLINGS = {"hanoi_env", "nsm_agent", "vla_agent"}


def _imports(path: Path) -> list[tuple[str, bool]]:
    """(top-level module, imported at module level?) for every import in ``path``."""
    tree = ast.parse(path.read_text())
    top_level = {id(node) for node in tree.body}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(alias.name.split(".")[0], id(node) in top_level) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.module.split(".")[0], id(node) in top_level))
    return found


def test_no_sibling_package_is_imported():
    for path in PACKAGE_DIR.rglob("*.py"):
        names = {name for name, _ in _imports(path)}
        assert not names & SIBLINGS, f"{path} imports {names & SIBLINGS}"


def test_optional_extras_are_imported_only_where_needed():
    for path in PACKAGE_DIR.rglob("*.py"):
        for name, module_level in _imports(path):
            if name == "gymnasium":
                assert path.name == "gym.py"
            if name == "matplotlib":
                assert path.name == "plot.py" and not module_level


def test_importing_the_package_and_cli_pulls_in_no_extra():
    code = (
        "import sys, energy_meter, energy_meter.cli, energy_meter.runner; "
        "print(sorted(m for m in ('gymnasium', 'matplotlib') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_dependencies_are_only_nvml_and_psutil():
    pyproject = Path(__file__).parents[2] / "packages" / "energy-meter" / "pyproject.toml"
    project = tomllib.loads(pyproject.read_text())["project"]
    assert sorted(d.split(">")[0].split("=")[0] for d in project["dependencies"]) == [
        "nvidia-ml-py", "psutil"
    ]
    assert project["scripts"] == {"energy-meter": "energy_meter.cli:main"}
