"""Shared by the bench scripts: where their figures go."""

from __future__ import annotations

from pathlib import Path

BENCHMARKS_MD = Path(__file__).resolve().parents[1] / "docs" / "BENCHMARKS.md"


def append_to_benchmarks(text: str) -> None:
    """Append ``text`` (a Markdown section) to docs/BENCHMARKS.md."""
    with open(BENCHMARKS_MD, "a") as f:
        f.write("\n" + text)
