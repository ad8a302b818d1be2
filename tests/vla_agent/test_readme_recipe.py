"""The vla-agent README's small offline recipe runs as written: collect, backbone, finetune, evaluate."""

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[2] / "packages" / "vla-agent" / "README.md"
MARKER = "<!-- recipe: small-offline -->"


def recipe() -> list[list[str]]:
    """The commands of the fenced block after MARKER (continuation lines joined)."""
    text = README.read_text()
    block = re.search(re.escape(MARKER) + r"\s*```bash\n(.*?)```", text, re.S)
    assert block, f"{README} has no {MARKER} block"
    joined = block.group(1).replace("\\\n", " ")
    return [shlex.split(line) for line in joined.splitlines() if line.strip() and not line.startswith("#")]


def test_the_recipe_is_the_documented_path():
    tools = [cmd[0] for cmd in recipe()]
    assert tools == ["hanoi-env", "vla-agent", "vla-agent", "hanoi-bench"]


@pytest.mark.slow
def test_the_small_offline_recipe_runs_as_written(tmp_path):
    pytest.importorskip("lerobot")
    pytest.importorskip("peft")
    bin_dir = Path(sys.executable).parent
    for cmd in recipe():
        r = subprocess.run([str(bin_dir / cmd[0]), *cmd[1:]], cwd=tmp_path, capture_output=True, text=True,
                           timeout=1800)
        assert r.returncode == 0, f"{shlex.join(cmd)}\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"
    (results,) = (tmp_path / "runs" / "results").glob("vla-pg_move*.jsonl")
    rows = [json.loads(line) for line in results.read_text().splitlines()]
    episodes = [r for r in rows if r["type"] == "episode"]
    assert len(episodes) == 1 and episodes[0]["error"] is None and episodes[0]["agent_record"]["inferences"] > 0
