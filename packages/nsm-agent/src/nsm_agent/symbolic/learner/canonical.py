"""One canonical domain among equivalent ones, so that learning gives the same bytes.

Two learned domains can differ only in spelling: which predicate is ``p1`` and which
``p2`` (predicates of the same kind and arity are interchangeable), in which direction a
binary predicate is read (``p(x, y)`` or ``p(y, x)``), and in the order of an action's
parameters. :func:`canonical_form` renames a domain into the smallest member of that
family (by a fixed sort key), and :class:`Renaming` carries a valuation along.
:func:`choose` takes, among several equally simple domains (every optimal model of the
learner), the one whose canonical form is smallest: the learner's answer no longer
depends on which of clingo's threads found a model first.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, replace

from nsm_agent.symbolic.domain import ActionSchema, Atom, Domain, Fact, Predicate, Roles, Valuation


@dataclass(frozen=True)
class Renaming:
    """A renaming of predicates (with optional argument swap) and of action parameters.

    ``predicates[old] = (new, swapped)``; ``parameters[action][i - 1]`` is the new index
    of old parameter ``i``.
    """

    predicates: dict[str, tuple[str, bool]]
    parameters: dict[str, tuple[int, ...]]

    def atom(self, atom: Atom, action: str) -> Atom:
        new, swapped = self.predicates[atom.predicate]
        args = tuple(self.parameters[action][i - 1] for i in atom.args)
        return Atom(new, args[::-1] if swapped else args)

    def fact(self, fact: Fact) -> Fact:
        name, *args = fact
        if name not in self.predicates:  # e.g. ``distinct``
            return fact
        new, swapped = self.predicates[name]
        return (new, *(args[::-1] if swapped else args))

    def action_args(self, action: str, args: Sequence[str]) -> tuple[str, ...]:
        perm = self.parameters[action]
        out = [""] * len(args)
        for i, value in enumerate(args):
            out[perm[i] - 1] = value
        return tuple(out)

    def domain(self, domain: Domain) -> Domain:
        """``domain`` renamed (predicates listed in their new order, atoms sorted)."""
        by_new = {new: p for p in domain.predicates for new, _ in [self.predicates[p.name]]}
        predicates = tuple(
            Predicate(new, by_new[new].arity, by_new[new].static) for new in sorted(by_new, key=_name_key)
        )
        actions = []
        for a in domain.actions:
            perm = self.parameters[a.name]

            def atoms(xs: Iterable[Atom], name: str = a.name) -> tuple[Atom, ...]:
                return tuple(sorted((self.atom(x, name) for x in xs), key=_atom_key))

            def index(i: int | None, perm: tuple[int, ...] = perm) -> int | None:
                return perm[i - 1] if i is not None else None

            distinct = tuple(sorted(tuple(sorted((perm[i - 1], perm[j - 1]))) for i, j in a.distinct))
            roles = Roles(index(a.roles.moved), index(a.roles.onto), index(a.roles.source))
            actions.append(
                replace(a, pre=atoms(a.pre), add=atoms(a.add), delete=atoms(a.delete), distinct=distinct, roles=roles)
            )
        return replace(domain, predicates=predicates, actions=tuple(actions))

    def valuation(self, valuation: Valuation) -> Valuation:
        """``valuation`` spelled in the renamed domain's predicates and parameter order."""
        return replace(
            valuation,
            fluents=[frozenset(self.fact(f) for f in node) for node in valuation.fluents],
            statics=frozenset(self.fact(f) for f in valuation.statics),
            actions=[(name, self.action_args(name, args)) for name, args in valuation.actions],
        )


def _name_key(name: str) -> tuple[int, str]:
    digits = name.lstrip("p")
    return (int(digits), name) if digits.isdigit() else (0, name)


def _atom_key(atom: Atom) -> tuple:
    return (_name_key(atom.predicate), atom.args)


def sort_key(domain: Domain) -> str:
    """The total order canonical forms are compared by: the domain's JSON text."""
    return json.dumps(domain.to_json(), sort_keys=True)


def _predicate_renamings(domain: Domain) -> Iterator[dict[str, tuple[str, bool]]]:
    """Every renaming within (kind, arity) groups, with every choice of direction.

    New names go fluents first, then statics, each by arity (the learner's numbering).
    """
    groups: list[list[Predicate]] = []
    for static in (False, True):
        for arity in range(3):
            group = [p for p in domain.predicates if p.static == static and p.arity == arity]
            if group:
                groups.append(group)
    names = [f"p{i}" for i in range(1, len(domain.predicates) + 1)]
    slots: list[list[str]] = []
    k = 0
    for group in groups:
        slots.append(names[k : k + len(group)])
        k += len(group)
    binary = [p.name for p in domain.predicates if p.arity == 2]
    for orders in itertools.product(*(itertools.permutations(g) for g in groups)):
        base = {
            p.name: new
            for order, slot in zip(orders, slots, strict=True)
            for p, new in zip(order, slot, strict=True)
        }
        for flips in itertools.product((False, True), repeat=len(binary)):
            swapped = dict(zip(binary, flips, strict=True))
            yield {old: (new, swapped.get(old, False)) for old, new in base.items()}


def _parameter_orders(action: ActionSchema, fix_first: bool) -> Iterator[tuple[int, ...]]:
    """Permutations of the parameters (new index of each old one), ``fix_first``: 1 stays 1."""
    if fix_first and action.arity >= 1:
        for rest in itertools.permutations(range(2, action.arity + 1)):
            yield (1, *rest)
    else:
        yield from itertools.permutations(range(1, action.arity + 1))


def canonical_form(domain: Domain, fix_first: bool = True) -> tuple[Domain, Renaming]:
    """The smallest renaming of ``domain`` by :func:`sort_key`, and the renaming.

    ``fix_first`` keeps parameter 1 in place (the learner binds the moved object to it).
    Parameter orders are chosen per action, which is exact: actions do not share
    parameters, so each action's smallest spelling can be taken on its own.
    """
    best: tuple[str, Domain, Renaming] | None = None
    for predicates in _predicate_renamings(domain):
        parameters: dict[str, tuple[int, ...]] = {}
        for action in domain.actions:
            options = []
            for perm in _parameter_orders(action, fix_first):
                trial = Renaming(predicates, {action.name: perm})
                one = trial.domain(replace(domain, actions=(action,)))
                options.append((sort_key(replace(one, predicates=())), perm))
            parameters[action.name] = min(options)[1]
        renaming = Renaming(predicates, parameters)
        renamed = renaming.domain(domain)
        key = sort_key(renamed)
        if best is None or key < best[0]:
            best = (key, renamed, renaming)
    assert best is not None
    return best[1], best[2]


def choose(domains: Sequence[Domain], fix_first: bool = True) -> tuple[int, Domain, Renaming]:
    """Among equally simple ``domains``: the index of the chosen one, its canonical form
    and the renaming into it (the smallest canonical form wins)."""
    if not domains:
        raise ValueError("choose() needs at least one domain")
    forms = [(sort_key(d), i, d, r) for i, (d, r) in enumerate(canonical_form(x, fix_first) for x in domains)]
    _, i, domain, renaming = min(forms, key=lambda f: (f[0], f[1]))
    return i, domain, renaming
