"""CUDA synchronisation at window boundaries, so queued GPU work is counted in its window.

CUDA kernels run asynchronously: when ``meter.end()`` is called, work the window launched
may still be queued on the GPU, and its energy would fall into whatever window comes next.
Zeus synchronises by default (``sync_execution_with="torch"``); so does energy-meter, with
``torch.cuda.synchronize(device)`` for every measured GPU, before each boundary's reading.

``sync_cuda=None`` (default) synchronises at each boundary where PyTorch is imported and
has initialised CUDA by then (a process that never used CUDA has nothing queued, and is not
made to create a CUDA context); ``True`` requires PyTorch with CUDA now; ``False`` never
synchronises.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping, Sequence
from types import ModuleType

from energy_meter.errors import ConfigError

Synchroniser = Callable[[], None]


def _cuda_module(modules: Mapping[str, ModuleType]) -> ModuleType | None:
    torch = modules.get("torch")
    cuda = getattr(torch, "cuda", None)
    if cuda is None:
        return None
    try:
        return cuda if cuda.is_available() else None
    except Exception:  # a broken CUDA install must not stop measuring
        return None


def resolve_synchroniser(
    sync_cuda: bool | None,
    gpu_indices: Sequence[int],
    modules: Mapping[str, ModuleType] | None = None,
) -> tuple[Synchroniser | None, str]:
    """The function to call at each boundary (None: none) and a note saying what it does.

    ``gpu_indices`` are the CUDA indices measured (``gpu:K`` is ``cuda:K``); ``modules``
    replaces ``sys.modules`` (tests pass a FAKE torch).
    """
    if sync_cuda is not None and not isinstance(sync_cuda, bool):
        raise ConfigError(f"sync_cuda must be True, False or None (auto), got {sync_cuda!r}")
    modules = sys.modules if modules is None else modules
    if sync_cuda is False:
        return None, "CUDA is not synchronised at window boundaries (sync_cuda=False)"
    if sync_cuda and _cuda_module(modules) is None:
        raise ConfigError(
            "sync_cuda=True needs PyTorch with a CUDA device; import torch first, or pass "
            "sync_cuda=None (synchronise whenever PyTorch uses CUDA) or False"
        )
    devices = list(gpu_indices)

    def synchronise() -> None:
        cuda = getattr(modules.get("torch"), "cuda", None)
        if cuda is None or not cuda.is_initialized():
            return  # no CUDA context in this process: nothing can be queued
        for index in devices or [None]:
            cuda.synchronize(index)

    which = ", ".join(f"cuda:{i}" for i in devices) or "the current device"
    return synchronise, (
        f"CUDA work is synchronised ({which}) before every window boundary whenever PyTorch "
        "has initialised CUDA, so queued kernels count in the window that launched them"
    )
