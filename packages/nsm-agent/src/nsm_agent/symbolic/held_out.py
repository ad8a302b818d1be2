"""Complete graphs to verify a learned domain on, beyond those it was learned from.

``nsm-agent learn-domain --verify-up-to N`` verifies the learned domain on a complete
(``feasible``) graph of every block count up to N. Graphs come, in this order, from the
learning file itself, from node-transition files given with ``--verify-graphs`` (e.g.
written by ``hanoi-env collect --preset nsm-50 --n-blocks 5``), and else from running
that collector in a subprocess (one demonstration: it writes the feasible graph of
the N-block set). nsm-agent never imports hanoi-env; without it and without a file,
:class:`HeldOutError` says what to pass or install.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from nsm_agent.symbolic.bisimulation import minimal_bisimulation
from nsm_agent.symbolic.graph import TransitionGraph, read_node_transitions

COLLECT_BLOCKS = range(1, 8)  # what `hanoi-env collect --n-blocks` accepts


class HeldOutError(RuntimeError):
    """No complete graph of a requested size could be had."""


@dataclass(frozen=True)
class HeldOutGraph:
    """A complete graph and where it came from (a file path or the collector command)."""

    graph: TransitionGraph
    origin: str

    @property
    def blocks(self) -> int:
        return block_count(self.graph)


def block_count(graph: TransitionGraph) -> int:
    """Number of blocks in a graph's scene (objects of kind ``block`` in its nodes)."""
    names = {o for n in graph.nodes for o, pose in n.objects.items() if pose.kind == "block"}
    return len(names)


def feasible_graphs(path: str | Path) -> list[HeldOutGraph]:
    """The feasible graphs of a node-transition file (bisimulation-minimal)."""
    data = read_node_transitions(path)
    return [HeldOutGraph(minimal_bisimulation(g), str(path)) for g in data.of_kind("feasible")]


def _collector() -> str | None:
    exe = Path(sys.executable).with_name("hanoi-env")
    return str(exe) if exe.exists() else shutil.which("hanoi-env")


def collect(n_blocks: int, seed: int = 0, timeout: float = 600.0) -> list[HeldOutGraph]:
    """Feasible graphs written by ``hanoi-env collect`` for ``n_blocks`` blocks (subprocess).

    One ``nsm-50`` demonstration of ``n_blocks`` blocks (about 30 s on a 2-core CPU) into
    a temporary directory, removed afterwards; only its ``node_transitions.json`` is read.
    """
    if n_blocks not in COLLECT_BLOCKS:
        raise HeldOutError(f"hanoi-env collects {COLLECT_BLOCKS[0]} to {COLLECT_BLOCKS[-1]} blocks, not {n_blocks}")
    exe = _collector()
    if exe is None:
        raise HeldOutError(
            f"a complete {n_blocks}-block graph is not in the learning file: pass --verify-graphs FILE "
            f"(a node-transition file, e.g. from `hanoi-env collect --preset nsm-50 --episodes 1 "
            f"--n-blocks {n_blocks} --out DIR`), or install hanoi-env (pip install hanoi-env) so that "
            "nsm-agent can run that collector itself"
        )
    with tempfile.TemporaryDirectory(prefix="nsm-held-out-") as tmp:
        out = Path(tmp) / "collection"
        cmd = [exe, "collect", "--preset", "nsm-50", "--episodes", "1", "--n-blocks", str(n_blocks),
               "--seed", str(seed), "--out", str(out)]
        env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
        try:
            run = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
        except subprocess.TimeoutExpired as exc:
            raise HeldOutError(f"`{' '.join(cmd)}` did not finish within {timeout:.0f} s") from exc
        if run.returncode != 0:
            last = (run.stderr.strip().splitlines() or ["no output"])[-1]
            raise HeldOutError(f"`{' '.join(cmd)}` failed (exit {run.returncode}): {last}")
        origin = f"hanoi-env collect --preset nsm-50 --episodes 1 --n-blocks {n_blocks} --seed {seed}"
        return [HeldOutGraph(h.graph, origin) for h in feasible_graphs(out / "node_transitions.json")]


def largest_per_size(graphs: Iterable[HeldOutGraph]) -> dict[int, HeldOutGraph]:
    """One graph per block count (the first given of each size)."""
    out: dict[int, HeldOutGraph] = {}
    for g in graphs:
        out.setdefault(g.blocks, g)
    return out


def graphs_up_to(
    n_blocks: int,
    have: Sequence[HeldOutGraph],
    files: Sequence[str | Path] = (),
    seed: int = 0,
) -> list[HeldOutGraph]:
    """A complete graph for every block count above those in ``have`` up to ``n_blocks``.

    Sizes not in ``have`` are taken from ``files`` first, then collected with hanoi-env
    (raises :class:`HeldOutError` when neither can provide one).
    """
    if n_blocks < 1:
        raise HeldOutError(f"--verify-up-to must be at least 1, got {n_blocks}")
    sizes = {g.blocks for g in have}
    start = max(sizes, default=0) + 1
    from_files = largest_per_size(g for f in files for g in feasible_graphs(f))
    out = []
    for n in range(start, n_blocks + 1):
        out.append(from_files[n] if n in from_files else largest_per_size(collect(n, seed))[n])
    return out
