"""Lighter visual meshes for software rendering.

On machines without a GPU, MuJoCo renders through Mesa's software rasteriser, where the
triangle count dominates the cost of a frame: robosuite's Panda and its pedestal carry
about 180k visual triangles, almost all of them in a dozen meshes nobody needs at
256x256. :func:`simplify_visual_meshes` replaces every *visual-only* mesh (referenced only
by geoms of group 1, robosuite's visual group) above a face budget with a
quadric-decimated copy (``fast-simplification``, the Fast-Quadric-Mesh-Simplification
library; ``trimesh`` reads the source files), cached on disk. Collision meshes, and hence
the physics, are untouched; blocks and areas are primitives and unaffected.

MuJoCo has no mesh decimation of its own, hence this module.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from xml.etree.ElementTree import Element

import numpy as np

__all__ = ["default_cache_dir", "simplify_visual_meshes"]

_VERSION = "2"


def default_cache_dir() -> Path:
    """``$HANOI_ENV_CACHE`` or ``~/.cache/hanoi_env``, plus ``meshes``."""
    xdg = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    root = os.environ.get("HANOI_ENV_CACHE") or xdg / "hanoi_env"
    return Path(root) / "meshes"


def _decimated_path(src: Path, max_faces: int, cache_dir: Path) -> Path:
    digest = hashlib.sha1(f"{_VERSION}:{src.resolve()}:{src.stat().st_size}:{max_faces}".encode()).hexdigest()[:16]
    return cache_dir / f"{src.stem}-{digest}.obj"


def _decimate(src: Path, dst: Path, max_faces: int) -> bool:
    """Write a decimated copy of ``src`` to ``dst``; False if it is already small enough."""
    import fast_simplification
    import trimesh

    loaded = trimesh.load(src, force="mesh", process=False)
    # Rebuild from positions only: per-face normals/uvs in the file would keep coincident
    # vertices apart, and decimating such a triangle soup tears holes into the surface.
    mesh = trimesh.Trimesh(loaded.vertices, loaded.faces, process=True)
    if len(mesh.faces) <= max_faces:
        return False
    reduction = 1.0 - max_faces / len(mesh.faces)
    verts, faces = fast_simplification.simplify(
        np.asarray(mesh.vertices, dtype=np.float32), np.asarray(mesh.faces), target_reduction=reduction
    )
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_suffix(f".{os.getpid()}.tmp.obj")
    trimesh.Trimesh(verts, faces, process=False).export(tmp)
    os.replace(tmp, dst)  # atomic: parallel workers never see a half-written file
    return True


def simplify_visual_meshes(asset: Element, worldbody: Element, max_faces: int, cache_dir: Path | None = None) -> int:
    """Point visual-only meshes with more than ``max_faces`` faces at decimated copies.

    ``asset`` and ``worldbody`` are the MJCF elements of the assembled model (before it is
    compiled). Returns the number of meshes replaced.
    """
    cache_dir = cache_dir or default_cache_dir()
    usage: dict[str, set[str]] = {}
    for geom in worldbody.iter("geom"):
        mesh = geom.get("mesh")
        if mesh is not None:
            usage.setdefault(mesh, set()).add(geom.get("group", "0"))
    replaced = 0
    for mesh in asset.iter("mesh"):
        name, file = mesh.get("name"), mesh.get("file")
        if not file or usage.get(name) != {"1"}:
            continue
        src = Path(file)
        if not src.exists():
            continue
        dst = _decimated_path(src, max_faces, cache_dir)
        small_marker = dst.with_suffix(".small")
        if small_marker.exists():
            continue
        if dst.exists() or _decimate(src, dst, max_faces):
            mesh.set("file", str(dst))
            replaced += 1
        else:
            small_marker.parent.mkdir(parents=True, exist_ok=True)
            small_marker.touch()
    return replaced
