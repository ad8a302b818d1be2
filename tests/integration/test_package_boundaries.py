"""Packages compose through Gymnasium and files only: agents never import hanoi_env."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
INDEPENDENT = {"nsm_agent": "nsm-agent", "vla_agent": "vla-agent", "energy_meter": "energy-meter"}
OURS = {"hanoi_env", "nsm_agent", "vla_agent", "energy_meter"}


@pytest.mark.parametrize("module", sorted(INDEPENDENT))
def test_import_does_not_load_hanoi_env(module):
    pytest.importorskip(module)
    code = f"import sys, {module}; print(sorted(m for m in sys.modules if m.split('.')[0] in {sorted(OURS)!r}))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "hanoi_env" not in out, out


@pytest.mark.parametrize("module, dist", sorted(INDEPENDENT.items()))
def test_sources_never_import_another_of_our_packages(module, dist):
    src = ROOT / "packages" / dist / "src" / module
    offenders = []
    for path in src.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            offenders += [f"{path.relative_to(ROOT)}: {n}" for n in names if n.split(".")[0] in OURS - {module}]
    assert not offenders, offenders
