"""The observed relation of objects in a node, for ``geometric.lp``.

From the poses alone (the contact geometry of :mod:`.anchors`): for two objects, their
kinds and whether one rests directly on the other; for one object (or an object paired
with itself), its kind and whether anything rests on it. Static relations: kinds, same
object or not, and which is larger (half sizes). Relations are numbered in order of first
appearance; nothing here names a rule of any task.
"""

from __future__ import annotations

from collections.abc import Hashable

from nsm_agent.symbolic.graph import TransitionGraph
from nsm_agent.symbolic.learner.anchors import support_of


def _sign(a: float, b: float, tolerance: float = 1e-4) -> int:
    return 0 if abs(a - b) <= tolerance else (1 if a > b else -1)


def signature_facts(graph: TransitionGraph) -> str:
    """``fsig(N,X,Y,S)`` for every node and object pair, single object and none, and
    ``ssig(X,Y,S)`` for every object pair and single object (objects numbered 1..K)."""
    index = {o: i for i, o in enumerate(graph.objects, start=1)}
    ids: dict[Hashable, int] = {}

    def sid(key: Hashable) -> int:
        return ids.setdefault(key, len(ids) + 1)

    out = []
    sizes: dict[str, tuple[str, float]] = {}
    for n in graph.nodes:
        present = [o for o in graph.objects if o in n.objects]
        support = {o: support_of(n.objects, o) for o in present}
        covered = {s for s in support.values() if s is not None}
        out.append(f"fsig({n.index},0,0,{sid(('none',))}).")
        for x in present:
            kx = n.objects[x].kind
            sizes.setdefault(x, (kx, max(n.objects[x].half_size)))
            out.append(f"fsig({n.index},{index[x]},0,{sid(('one', kx, x in covered))}).")
            for y in present:
                ky = n.objects[y].kind
                if x == y:
                    key: tuple = ("self", kx, x in covered)
                else:
                    key = ("pair", kx, ky, support[x] == y, support[y] == x)
                out.append(f"fsig({n.index},{index[x]},{index[y]},{sid(key)}).")
    for x, (kx, sx) in sizes.items():
        out.append(f"ssig({index[x]},0,{sid(('static-one', kx))}).")
        for y, (ky, sy) in sizes.items():
            key = ("static-pair", kx, ky, x == y, _sign(sx, sy))
            out.append(f"ssig({index[x]},{index[y]},{sid(key)}).")
    return "\n".join(out)
