"""Shared by the benches that need an NSM collection on disk."""

from __future__ import annotations

from pathlib import Path


def nsm_collection_missing(root: Path) -> bool:
    """True (and says what to collect) when ``root`` holds no NSM collection."""
    if (root / "meta" / "info.json").exists():
        return False
    print(f"skipped: no NSM collection at {root}; make one with "
          f"`hanoi-env collect --preset nsm-50 --out {root}` (about 10 min here)")
    return True
