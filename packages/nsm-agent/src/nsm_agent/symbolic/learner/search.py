"""The learner's driver: incremental search over hyperparameters with clingo.

For one training graph, hyperparameters are tried from the simplest up: number of
objects (abstract mode only), total number of predicates, number of statics among them
(more statics first: a static relation is simpler than a changing one) and maximum
action arity. Each attempt is one time-limited clingo run; the first satisfiable one is
optimised for a short while (``schema.lp``'s ``#minimize``: low predicate arities, few
parameters, few atoms) and decoded into a :class:`~nsm_agent.symbolic.domain.Domain`.

Among equally simple domains the answer is fixed by a rule, not by clingo's thread race:
once the optimum is proven, every optimal domain is enumerated (models projected onto
the schema atoms) and the one with the smallest canonical spelling is taken
(:mod:`.canonical`); the same graph and settings then give the same domain, byte for
byte, on any number of threads.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Literal

import clingo

from nsm_agent.symbolic.domain import ActionSchema, Atom, Domain, Predicate, Valuation
from nsm_agent.symbolic.graph import TransitionGraph
from nsm_agent.symbolic.learner import canonical, facts
from nsm_agent.symbolic.learner.anchors import RoleHypothesis, edge_anchors
from nsm_agent.symbolic.learner.signature import signature_facts
from nsm_agent.symbolic.learner.solver import Status, available_threads, solve
from nsm_agent.symbolic.learner.verify import decode_valuation

ObjectMode = Literal["observed", "abstract"]
TIME_OUT = "the time limit ran out"
SCHEMA_ATOMS = ("arity/2", "fluent/1", "static/1", "larity/2", "pre/4", "add/4", "del/4", "neq/3")


@dataclass(frozen=True)
class Hyperparameters:
    objects: int
    fluents: int
    statics: int
    action_arity: int

    def __str__(self) -> str:
        return (
            f"objects={self.objects} fluents={self.fluents} statics={self.statics} "
            f"action_arity<={self.action_arity}"
        )


@dataclass(frozen=True)
class Attempt:
    """One clingo run of the search."""

    graph: str
    hyper: Hyperparameters
    status: Status
    seconds: float

    def __str__(self) -> str:
        return f"{self.graph}: {self.hyper}: {self.status} in {self.seconds:.2f} s"


@dataclass(frozen=True)
class LearnerConfig:
    """Search limits and solver settings of the learner.

    ``objects``: ``"observed"`` uses the graph's own objects, tied to each edge by the
    objects that observably take part in it (:mod:`.anchors`); ``"abstract"`` lets the
    solver invent ``min_objects`` .. K interchangeable objects with no such tie, as in
    Bonet & Geffner (2020) (much slower on graphs of 27 nodes and more). ``seed`` is
    clingo's; ``canonical`` enumerates the equally simple domains once the optimum is
    proven and takes the canonical one (:mod:`.canonical`), so that the output does not
    depend on the thread race (or on the seed, when the enumeration completes within
    ``optimise_time``).
    """

    max_predicates: int = 3
    max_action_arity: int = 3
    max_predicate_arity: int = 2
    objects: ObjectMode = "observed"
    min_objects: int = 1
    attempt_time_limit: float = 120.0
    optimise_time: float = 10.0
    threads: int = field(default_factory=available_threads)
    configuration: str = "auto"
    seed: int = 0
    canonical: bool = True

    def __post_init__(self) -> None:
        if self.objects not in ("observed", "abstract"):
            raise ValueError(f"objects must be 'observed' or 'abstract', got {self.objects!r}")
        if not 1 <= self.max_predicates <= 8:
            raise ValueError(f"max_predicates must be 1..8, got {self.max_predicates}")
        if not 0 <= self.max_action_arity <= 5:
            raise ValueError(f"max_action_arity must be 0..5, got {self.max_action_arity}")
        if not 0 <= self.max_predicate_arity <= 2:
            raise ValueError(f"max_predicate_arity must be 0..2, got {self.max_predicate_arity}")
        if self.min_objects < 1:
            raise ValueError(f"min_objects must be at least 1, got {self.min_objects}")
        if self.attempt_time_limit <= 0 or self.optimise_time < 0:
            raise ValueError("attempt_time_limit must be positive and optimise_time not negative")
        if self.threads < 1:
            raise ValueError(f"threads must be at least 1, got {self.threads}")
        if self.seed < 0:
            raise ValueError(f"seed must not be negative, got {self.seed}")


class NoModelError(RuntimeError):
    """No domain within the search limits explains the graph."""

    def __init__(self, graph: str, attempts: list[Attempt], reason: str = ""):
        self.graph = graph
        self.attempts = attempts
        self.reason = reason
        timeouts = [a for a in attempts if a.status == "timeout"]
        lines = [f"no domain within the search limits explains {graph}{': ' + reason if reason else ''}"]
        lines.append(f"  hyperparameters tried ({len(attempts)}, {len(timeouts)} timed out):")
        lines += [f"    {a}" for a in attempts]
        super().__init__("\n".join(lines))


@dataclass
class SchemaModel:
    """The learner's answer for one training graph."""

    domain: Domain
    graph: TransitionGraph
    hyper: Hyperparameters
    optimal: bool
    cost: list[int]
    attempts: list[Attempt]
    seconds: float
    valuation: Valuation  # of the training graph, over the learner's objects
    equally_simple: int = 1  # optimal domains enumerated (the canonical one was taken)
    canonical: bool = False  # chosen among all of them (the enumeration completed)


def hyperparameters(config: LearnerConfig, graph: TransitionGraph) -> Iterator[Hyperparameters]:
    """The search order, simplest first."""
    k_max = len(graph.objects)
    ks = [k_max] if config.objects == "observed" else range(min(config.min_objects, k_max), k_max + 1)
    single = len(graph.nodes) == 1
    for k in ks:
        for total in range(1, config.max_predicates + 1):
            for statics in range(total - (0 if single else 1), -1, -1):
                for arity in range(0, config.max_action_arity + 1):
                    yield Hyperparameters(k, total - statics, statics, arity)


def learn_schema(
    graph: TransitionGraph,
    config: LearnerConfig,
    deadline: float | None = None,
    name: str = "nsm-learned",
    open_world: bool = False,
    geometric: bool = False,
    specific: bool = False,
) -> SchemaModel:
    """Find the simplest domain that reproduces ``graph`` (raises :class:`NoModelError`).

    By default the graph is complete: each node's applicable ground actions are exactly
    its edges. ``open_world`` reads it as a record of what was seen (demonstrations): every
    edge must be a ground action leading to its target, and distinct nodes must differ,
    but a ground action without an edge is "not seen", not "impossible". With the
    observed objects, an object absent from a node's scene takes part in no atom or
    action there (``absent/2`` facts). Two biases for that reading: ``geometric``, an
    atom's truth is a function of its objects' observed relation (``geometric.lp``,
    :mod:`.signature`); ``specific``, every parameter atom true before all of an action's
    edges is a precondition (``specific.lp``).
    """
    start = time.monotonic()
    deadline = deadline if deadline is not None else start + 10 * config.attempt_time_limit
    if not graph.edges:
        raise NoModelError(graph.name, [], "the graph has no edges, so there is nothing to learn")
    encodings = ["schema.lp", "transitions.lp", "distinct.lp"]
    observed = config.objects == "observed"
    if (open_world or geometric or specific) and not observed:
        raise ValueError("open-world learning needs objects='observed' (the demonstrations' own objects)")
    if (geometric or specific) and not open_world:
        raise ValueError("geometric and specific are biases of open-world learning (open_world=True)")
    extra = ""
    if geometric:
        encodings.append("geometric.lp")
        extra = signature_facts(graph)
    if specific:
        encodings.append("specific.lp")
    anchors = edge_anchors(graph) if observed else None
    if not observed:
        encodings.append("symmetry.lp")
    attempts: list[Attempt] = []
    for hyper in hyperparameters(config, graph):
        remaining = deadline - time.monotonic()
        if remaining < 1.0:
            raise NoModelError(graph.name, attempts, TIME_OUT)
        bindings = facts.Bindings(hyper.objects, range(hyper.action_arity + 1))
        # Parameters are interchangeable, so the moved object may as well be the first.
        roles = RoleHypothesis(moved=1) if observed else None
        text = "\n".join(
            [
                facts.graph_facts(graph, hyper.objects, absent=observed),
                bindings.facts(),
                facts.candidate_facts(graph, anchors, bindings, roles),
                "partial." if open_world else "",
                extra,
            ]
        )
        outcome = solve(
            encodings,
            text,
            {"nf": hyper.fluents, "ns": hyper.statics, "ka": hyper.action_arity, "pa": config.max_predicate_arity},
            time_limit=min(config.attempt_time_limit, remaining),
            optimise=True,
            optimise_time=config.optimise_time,
            threads=config.threads,
            configuration=config.configuration,
            seed=config.seed,
            project=SCHEMA_ATOMS if config.canonical else (),
        )
        attempts.append(Attempt(graph.name, hyper, outcome.status, outcome.seconds))
        if outcome.has_model:
            models = outcome.optimal_models or [outcome.symbols]
            raw = [decode_domain(symbols, graph, name) for symbols in models]
            chosen, domain, renaming = canonical.choose(raw, fix_first=observed)
            objects = graph.objects if observed else [f"o{i}" for i in range(1, hyper.objects + 1)]
            valuation = decode_valuation(models[chosen], raw[chosen], graph, objects)
            return SchemaModel(
                domain=domain,
                graph=graph,
                hyper=hyper,
                optimal=outcome.status == "optimal",
                cost=outcome.cost,
                attempts=attempts,
                seconds=time.monotonic() - start,
                valuation=renaming.valuation(valuation),
                equally_simple=len(models),
                canonical=outcome.enumerated,
            )
    raise NoModelError(graph.name, attempts)


def decode_domain(symbols: list[clingo.Symbol], graph: TransitionGraph, name: str) -> Domain:
    """Build a :class:`Domain` from the shown atoms of a ``schema.lp`` model."""
    rows: dict[str, list[tuple[int, ...]]] = {}
    for s in symbols:
        if s.type == clingo.SymbolType.Function and s.name in (
            "arity", "fluent", "static", "larity", "pre", "add", "del", "neq",
        ):
            rows.setdefault(s.name, []).append(tuple(a.number for a in s.arguments))
    arity = dict(rows.get("arity", []))
    statics = {p for (p,) in rows.get("static", [])}
    names = {p: f"p{p}" for p in sorted(arity)}
    predicates = tuple(Predicate(names[p], arity[p], p in statics) for p in sorted(arity))
    labels = graph.labels
    actions = []
    for lid, a in sorted(rows.get("larity", [])):

        def atoms(kind: str, lid: int = lid) -> tuple[Atom, ...]:
            found = sorted((p, i, j) for (lab, p, i, j) in rows.get(kind, []) if lab == lid)
            return tuple(Atom(names[p], (i, j)[: arity[p]]) for p, i, j in found)

        actions.append(
            ActionSchema(
                name=facts.action_name(labels[lid]),
                arity=a,
                pre=atoms("pre"),
                add=atoms("add"),
                delete=atoms("del"),
                distinct=tuple(sorted((i, j) for (lab, i, j) in rows.get("neq", []) if lab == lid)),
            )
        )
    return Domain(name=name, predicates=predicates, actions=tuple(actions))
