"""Which objects an edge observably involves, from the nodes' object poses.

For an edge between two recorded nodes: the object that *moves* (by far the largest
displacement), and what it *rests on* before and after (the object right below it whose
footprint overlaps its own and whose top surface touches its bottom). This is geometry
of pick-and-place demonstrations, not a rule of any task: it ties the learner's ground
actions to real objects (``anchor.lp``) and gives each action parameter its meaning in
the world (:class:`~nsm_agent.symbolic.domain.Roles`): the driver offers each edge
only the bindings that bind its participants (:func:`candidate_bindings`).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from nsm_agent.symbolic.graph import Node, ObjectPose, TransitionGraph

MIN_MOVE = 0.01  # m: below this, an object counts as still
DOMINANCE = 2.0  # the moved object moves at least this many times more than any other
CONTACT_TOLERANCE = 0.01  # m: |gap| between a bottom and a top surface that counts as resting


@dataclass(frozen=True)
class EdgeAnchor:
    """The observed participants of one edge (``None`` where poses do not tell)."""

    moved: str | None
    before: str | None
    after: str | None


def moved_object(source: Node, target: Node) -> str | None:
    """The one object whose position changes along the edge, if exactly one clearly does."""
    shifts = sorted(
        (
            (math.dist(source.objects[o].position, target.objects[o].position), o)
            for o in source.objects
            if o in target.objects
        ),
        reverse=True,
    )
    if not shifts or shifts[0][0] < MIN_MOVE:
        return None
    if len(shifts) > 1 and shifts[0][0] < DOMINANCE * shifts[1][0]:
        return None
    return shifts[0][1]


def support_of(objects: Mapping[str, ObjectPose], name: str) -> str | None:
    """The object ``name`` rests on: footprints overlap and surfaces touch."""
    me = objects[name]
    best: tuple[float, str] | None = None
    for other, pose in objects.items():
        if other == name:
            continue
        overlap = all(
            abs(pose.position[k] - me.position[k]) < pose.half_size[k] + me.half_size[k] for k in (0, 1)
        )
        if overlap and abs(me.bottom - pose.top) <= CONTACT_TOLERANCE and (best is None or pose.top > best[0]):
            best = (pose.top, other)
    return best[1] if best else None


def edge_anchors(graph: TransitionGraph) -> list[EdgeAnchor]:
    """One :class:`EdgeAnchor` per edge of ``graph``, in edge order."""
    out = []
    for e in graph.edges:
        src, dst = graph.nodes[e.source], graph.nodes[e.target]
        moved = moved_object(src, dst)
        before = support_of(src.objects, moved) if moved else None
        after = support_of(dst.objects, moved) if moved else None
        out.append(EdgeAnchor(moved, before, after))
    return out


@dataclass(frozen=True)
class RoleHypothesis:
    """Which parameters bind an edge's observed participants (1-based; ``None``: any).

    The moved object is bound to parameter ``moved``; the objects it rests on before
    and after are bound to ``source`` and ``onto`` where given, and are among the
    arguments in any case.
    """

    moved: int
    onto: int | None = None
    source: int | None = None


def candidate_bindings(
    anchor: EdgeAnchor, arity: int, objects: Sequence[str], roles: RoleHypothesis
) -> list[tuple[str, ...]] | None:
    """The argument tuples of ``arity`` an edge with ``anchor`` may take (``None``: any)."""
    if anchor.moved is None:
        return None
    fixed: dict[int, str] = {}
    for index, obj in ((roles.moved, anchor.moved), (roles.onto, anchor.after), (roles.source, anchor.before)):
        if index is None or obj is None:
            continue
        if index > arity or fixed.get(index, obj) != obj:
            return []
        fixed[index] = obj
    free = [i for i in range(1, arity + 1) if i not in fixed]
    needed = {o for o in (anchor.before, anchor.after) if o is not None}
    out = []
    for combo in itertools.product(objects, repeat=len(free)):
        args = dict(fixed)
        args.update(zip(free, combo, strict=True))
        binding = tuple(args[i] for i in range(1, arity + 1))
        if needed <= set(binding):
            out.append(binding)
    return out
