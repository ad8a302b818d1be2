"""Fixtures for the energy-meter tests; the FAKE hardware itself lives in em_fakes.py."""

from __future__ import annotations

from pathlib import Path

import pytest
from em_fakes import FakeClock, RaplTree


@pytest.fixture
def clock() -> FakeClock:
    """A clock the test advances by hand."""
    return FakeClock()


@pytest.fixture
def rapl_tree(tmp_path: Path) -> RaplTree:
    """An empty FAKE /sys/class/powercap under tmp_path."""
    root = tmp_path / "powercap"
    root.mkdir()
    return RaplTree(root)
