"""Reading a model's files: every failure names the file; recorded library versions are compared.

A damaged or truncated file otherwise surfaces as the reading library's own message (a
``KeyError: 235`` from a cut pickle, a safetensors header error) without saying which of a
model's dozen files it came from.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable, Mapping
from importlib import metadata
from pathlib import Path
from typing import Any, TypeVar

__all__ = ["LibraryVersionWarning", "ModelFileReadError", "check_versions", "read_json", "read_model_file"]

T = TypeVar("T")
DAMAGED = "the model is damaged: train it again (nsm-agent train) or reinstall nsm-agent"
# the libraries whose objects a model stores (pickles, tensors), compared with the installed ones
STORED_WITH = ("torch", "scikit-learn", "numpy", "safetensors", "diffusers")
# those whose stored objects are bound to the major version: scikit-learn's pickled estimators
# (torch's safetensors and numpy's pickled arrays load across majors: numpy 1.26 -> 2.4 is tested)
REFUSED_ACROSS_MAJORS = ("scikit-learn",)


class ModelFileReadError(ValueError):
    """A model file that is missing or cannot be read (the message names it)."""


class LibraryVersionWarning(UserWarning):
    """A model written with another minor version of a library it stores objects of."""


def read_model_file(path: Path, reader: Callable[[Path], T], what: str) -> T:
    """``reader(path)``, any failure a :class:`ModelFileReadError` naming ``path`` and ``what`` it holds."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileReadError(f"{path}: missing ({what}); {DAMAGED}")
    try:
        return reader(path)
    except Exception as exc:  # each library raises its own types for a cut or corrupted file
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise ModelFileReadError(f"{path}: cannot be read as {what} ({type(exc).__name__}"
                                 f"{': ' + detail[:200] if detail else ''}); {DAMAGED}") from exc


def read_json(path: Path, what: str = "JSON") -> Any:
    """A model's JSON file (:func:`read_model_file`)."""
    return read_model_file(path, lambda p: json.loads(p.read_text()), what)


def _major_minor(version: str) -> tuple[int, int] | None:
    parts = version.split("+")[0].split(".")
    try:
        return int(parts[0]), int(parts[1]) if len(parts) > 1 else 0
    except ValueError:
        return None


def check_versions(recorded: Mapping[str, str | None], source: Path) -> list[str]:
    """Compare a manifest's recorded library versions with the installed ones.

    Another major version of a library in ``REFUSED_ACROSS_MAJORS`` is a
    :class:`ModelFileReadError` (its pickles are not meant to load there); any other major or
    minor difference in ``STORED_WITH`` gives one :class:`LibraryVersionWarning` listing every
    such library. Returns the differences that were warned about."""
    refused, warned = [], []
    for name in STORED_WITH:
        wanted = recorded.get(name)
        if not wanted:
            continue
        try:
            have = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue  # a library this code path does not import (diffusers without the skills extra)
        w, h = _major_minor(str(wanted)), _major_minor(have)
        if w is None or h is None or w == h:
            continue
        major = w[0] != h[0] and name in REFUSED_ACROSS_MAJORS
        (refused if major else warned).append(f"{name} {wanted} (installed: {have})")
    if refused:
        raise ModelFileReadError(f"{source}: written with {', '.join(refused)}: another major version; "
                                 f"install the recorded version or {DAMAGED.split(': ', 1)[1]}")
    if warned:
        warnings.warn(f"{source}: written with {', '.join(warned)}; it loads, but its results may differ "
                      "slightly from the recorded ones", LibraryVersionWarning, stacklevel=3)
    return warned
