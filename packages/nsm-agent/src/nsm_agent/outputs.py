"""Output paths checked before any work starts (a search or a training is never lost to a bad ``--out``)."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["OutputPathError", "check_output_dir", "check_output_file"]


class OutputPathError(ValueError):
    """An output path that cannot be written (a file where a folder is needed, or the reverse, or read-only)."""


def _writable_ancestor(path: Path, flag: str) -> None:
    """The nearest existing ancestor of ``path`` must be a folder this process can write."""
    existing = next((p for p in path.parents if p.exists()), None)
    if existing is None:
        return
    if not existing.is_dir():
        raise OutputPathError(f"{flag} {path}: {existing} is a file, not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise OutputPathError(f"{flag} {path}: {existing} is not writable")


def check_output_dir(path: Path, flag: str = "--out") -> None:
    """``path`` is (or can be made) a folder this process can write into."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputPathError(f"{flag} {path} is a file; give a folder")
    if path.is_dir():
        if not os.access(path, os.W_OK | os.X_OK):
            raise OutputPathError(f"{flag} {path} is not writable")
        return
    _writable_ancestor(path, flag)


def check_output_file(path: Path, flag: str = "--out") -> None:
    """``path`` is (or can be made) a file this process can write."""
    path = Path(path)
    if path.is_dir():
        raise OutputPathError(f"{flag} {path} is a folder; give a file name")
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputPathError(f"{flag} {path} is not writable")
    _writable_ancestor(path, flag)
