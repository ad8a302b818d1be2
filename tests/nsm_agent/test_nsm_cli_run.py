"""``nsm-agent run`` leaves existing results alone unless told to continue or replace them."""

import subprocess
import sys

import pytest


def test_run_into_existing_results_is_refused_and_keeps_them(tmp_path):
    pytest.importorskip("hanoi_env")
    out = tmp_path / "out"
    out.mkdir()
    kept = out / "nsm_hanoi3.jsonl"
    kept.write_text('{"type": "header", "earlier": "results"}\n')
    r = subprocess.run([sys.executable, "-m", "nsm_agent.cli", "run", "--episodes", "1", "--out", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 2, r.stderr[-2000:]
    assert "exists; pass --resume to continue it or --overwrite to start over" in r.stderr
    assert "--overwrite" not in r.stderr.splitlines()[0]  # the harness was not told to overwrite
    assert kept.read_text() == '{"type": "header", "earlier": "results"}\n'


def test_run_takes_resume_or_overwrite_not_both(tmp_path):
    r = subprocess.run([sys.executable, "-m", "nsm_agent.cli", "run", "--resume", "--overwrite", "--out",
                        str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "not allowed with argument" in r.stderr
