"""Learn a domain from a node-transition file, end to end, and use it.

:func:`learn_domain` runs the whole symbolic pipeline:

1. read the file and compact every graph by minimal bisimulation (demonstration graphs
   first merged by observed state);
2. learn on the smallest complete (``feasible``) graph, with the ASP learner;
3. find the learned actions' parameter roles (moved object, what it goes onto, where it
   came from) on that graph;
4. verify the domain on every other feasible graph of the file (and check that it
   explains every demonstrated transition); if any fails, learn again on the next
   larger graph;
5. train the grounding classifiers on the valuations of all nodes;
6. verify it on held-out complete graphs (``held_out``: larger games than the file has,
   e.g. written by hanoi-env's collector), recording the outcome rather than enforcing it;
7. write ``domain.pddl``, ``domain.json``, ``grounding.json``, ``learning.json`` and
   ``report.md``.

``source="demonstrations"`` learns from the demonstrated edges alone (the first
``demonstrations`` episodes, :func:`first_demonstrations`), read open-world; the
feasible graphs are then only held out.

:class:`LearnedDomain` is the result, and what the agent loads at run time.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from nsm_agent.symbolic.bisimulation import merge_observed, minimal_bisimulation
from nsm_agent.symbolic.describe import describe
from nsm_agent.symbolic.domain import Domain, Fact, Valuation, fact_str
from nsm_agent.symbolic.graph import (
    GraphFormatError,
    ObjectPose,
    TransitionGraph,
    read_node_transitions,
)
from nsm_agent.symbolic.grounding import Grounder, GroundingError
from nsm_agent.symbolic.held_out import HeldOutGraph, block_count, largest_per_size
from nsm_agent.symbolic.isomorphism import explore, matches
from nsm_agent.symbolic.learner.search import (
    TIME_OUT,
    Attempt,
    LearnerConfig,
    NoModelError,
    learn_schema,
)
from nsm_agent.symbolic.learner.verify import (
    VerificationError,
    explains_transition,
    find_valuation,
    infer_roles,
)
from nsm_agent.symbolic.pddl_io import DISTINCT, domain_to_pddl, problem_to_pddl
from nsm_agent.symbolic.planners import Plan, PlanStep
from nsm_agent.symbolic.planners import plan as run_planner

DOMAIN_NAME = "nsm-learned"
Sample = tuple[dict[str, ObjectPose], frozenset[Fact]]
FILES = ("domain.pddl", "domain.json", "grounding.json", "learning.json", "report.md")
SOURCES = ("feasible", "demonstrations")
BIASES = ("geometric", "specific")  # of open-world learning: see learn_schema


@dataclass(frozen=True)
class StepObjects:
    """The real objects a ground plan step involves, by their learned roles."""

    action: str
    args: tuple[str, ...]
    moved: str | None
    onto: str | None
    source: str | None


@dataclass
class GraphCheck:
    """One verification: the domain reproduces the graph (``ok``) or why not (``reason``).

    For held-out graphs also: the block count, where the graph came from, and the
    independent check (:mod:`~nsm_agent.symbolic.isomorphism`): ``isomorphic``, and the
    number of states and transitions the domain reaches from the start state (from
    the verifier's valuation, else grounded from the start node's poses).
    """

    name: str
    nodes: int
    edges: int
    objects: int
    seconds: float
    ok: bool
    reason: str = ""
    blocks: int = 0
    origin: str = ""
    isomorphic: bool | None = None
    reachable_states: int | None = None
    reachable_edges: int | None = None


@dataclass
class LearningReport:
    """Everything about one learning run (``learning.json``)."""

    graph_file: str
    training_graph: str = ""
    training_size: tuple[int, int, int] = (0, 0, 0)
    hyperparameters: dict[str, int] = field(default_factory=dict)
    optimal: bool = False
    cost: list[int] = field(default_factory=list)
    attempts: list[str] = field(default_factory=list)
    checks: list[GraphCheck] = field(default_factory=list)
    fallbacks: list[str] = field(default_factory=list)
    held_out: list[GraphCheck] = field(default_factory=list)
    source: str = "feasible"
    demonstrations: int | None = None  # episodes learned from (source "demonstrations")
    biases: list[str] = field(default_factory=list)  # open-world biases used (BIASES)
    equally_simple: int = 1  # equally simple domains found; the canonical one was taken
    canonical: bool = False  # chosen among all of them (so the output is reproducible)
    meanings: list[str] = field(default_factory=list)
    roles: dict[str, dict[str, int | None]] = field(default_factory=dict)
    grounding_accuracy: dict[str, float] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    config: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> LearningReport:
        data = dict(data)
        data["checks"] = [GraphCheck(**c) for c in data.get("checks", [])]
        data["held_out"] = [GraphCheck(**c) for c in data.get("held_out", [])]
        data["training_size"] = tuple(data.get("training_size", (0, 0, 0)))
        return cls(**data)


class LearnedDomain:
    """A learned domain with its grounding models: facts from poses, problems, plans."""

    def __init__(self, domain: Domain, grounder: Grounder, report: LearningReport):
        self.domain = domain
        self.grounder = grounder
        self.report = report

    # -- PDDL ------------------------------------------------------------------------
    @property
    def domain_pddl(self) -> str:
        r = self.report
        comment = (
            f"Learned by nsm-agent from {Path(r.graph_file).name}, graph {r.training_graph} "
            f"({r.training_size[0]} nodes, {r.training_size[1]} edges)."
        )
        if r.source == "demonstrations":
            comment += f"\nFrom {r.demonstrations} demonstrations alone (open world)."
        return domain_to_pddl(self.domain, comment)

    def ground_state(self, objects: Mapping[str, ObjectPose | Mapping[str, Any]]) -> frozenset[Fact]:
        """Facts (fluents and statics) of the state given by object poses and sizes."""
        return self.grounder.ground(objects)

    def ground_goal(self, objects: Mapping[str, ObjectPose | Mapping[str, Any]]) -> frozenset[Fact]:
        """The fluent facts of a goal configuration (statics belong to the init)."""
        fluents = {p.name for p in self.domain.fluents}
        return frozenset(f for f in self.grounder.ground(objects) if f[0] in fluents)

    def make_problem(
        self,
        init_facts: Iterable[Fact],
        goal_facts: Iterable[Fact],
        objects: Sequence[str] | None = None,
        name: str = "task",
    ) -> str:
        """A PDDL problem (``distinct`` facts are added where the domain needs them)."""
        init, goal = set(init_facts), set(goal_facts)
        if objects is None:
            objects = sorted({o for f in init | goal for o in f[1:]})
        return problem_to_pddl(self.domain, list(objects), init, goal, name)

    def problem_from_poses(
        self,
        init_objects: Mapping[str, ObjectPose | Mapping[str, Any]],
        goal_objects: Mapping[str, ObjectPose | Mapping[str, Any]],
        name: str = "task",
    ) -> str:
        """Ground an initial and a goal configuration and write the PDDL problem."""
        if set(init_objects) != set(goal_objects):
            raise GroundingError(
                f"the goal names other objects than the initial state: {sorted(set(init_objects) ^ set(goal_objects))}"
            )
        return self.make_problem(
            self.ground_state(init_objects), self.ground_goal(goal_objects), sorted(init_objects), name
        )

    def plan(
        self, problem: str | Path, planner: str = "auto", search: str | None = None, timeout: float = 60.0
    ) -> Plan:
        return run_planner(self.domain_pddl, problem, planner=planner, search=search, timeout=timeout)

    def step_objects(self, step: PlanStep | Sequence[str]) -> StepObjects:
        """Which object a plan step moves, onto what, and from where (learned roles)."""
        if not isinstance(step, PlanStep):
            step = PlanStep(str(step[0]).lower(), tuple(str(a).lower() for a in step[1:]))
        action = self.domain.action(step.action)
        if len(step.args) != action.arity:
            raise ValueError(f"{step}: {action.name} takes {action.arity} arguments")

        def arg(index: int | None) -> str | None:
            return step.args[index - 1] if index is not None else None

        r = action.roles
        return StepObjects(action.name, step.args, arg(r.moved), arg(r.onto), arg(r.source))

    def verify(self, graph: TransitionGraph, time_limit: float = 300.0) -> Valuation:
        """A valuation of ``graph`` with this domain fixed (raises ``VerificationError``)."""
        return find_valuation(self.domain, graph, time_limit=time_limit)

    # -- files -----------------------------------------------------------------------
    def save(self, out_dir: str | Path) -> Path:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "domain.pddl").write_text(self.domain_pddl)
        (out / "domain.json").write_text(json.dumps(self.domain.to_json(), indent=1))
        (out / "grounding.json").write_text(json.dumps(self.grounder.to_json()))
        (out / "learning.json").write_text(json.dumps(self.report.to_json(), indent=1))
        (out / "report.md").write_text(render_report(self))
        return out

    @classmethod
    def load(cls, directory: str | Path) -> LearnedDomain:
        d = Path(directory)
        missing = [f for f in FILES[1:4] if not (d / f).is_file()]
        if missing:
            raise FileNotFoundError(f"{d} is not a learned-domain directory: missing {missing}")
        from nsm_agent.model_files import read_model_file

        domain = read_model_file(d / "domain.json", lambda p: Domain.from_json(json.loads(p.read_text())),
                                 "a learned domain")
        grounder = read_model_file(d / "grounding.json",
                                   lambda p: Grounder.from_json(domain, json.loads(p.read_text())), "a grounding")
        report = read_model_file(d / "learning.json", lambda p: LearningReport.from_json(json.loads(p.read_text())),
                                 "a learning report")
        return cls(domain, grounder, report)


def training_ladder(graphs: Sequence[TransitionGraph]) -> list[TransitionGraph]:
    """One graph per size, smallest first: learn on the first, fall back to the next."""
    ladder: list[TransitionGraph] = []
    seen: set[tuple[int, int, int]] = set()
    for g in sorted(graphs, key=lambda g: (len(g.nodes), len(g.edges), len(g.objects), g.name)):
        key = (len(g.nodes), len(g.edges), len(g.objects))
        if key not in seen:
            seen.add(key)
            ladder.append(g)
    return ladder


def learn_domain(
    graph_file: str | Path,
    out_dir: str | Path | None = None,
    time_limit: float = 600.0,
    config: LearnerConfig | None = None,
    verify_time_limit: float = 120.0,
    *,
    source: str = "feasible",
    demonstrations: int | None = None,
    held_out: Sequence[HeldOutGraph] = (),
    biases: Sequence[str] = (),
) -> LearnedDomain:
    """Learn, verify and ground a domain from a node-transition file.

    ``time_limit`` bounds the search over all training graphs; each verification is
    bounded by ``verify_time_limit``. ``source`` is ``"feasible"`` (learn on the file's
    complete graphs, smallest first) or ``"demonstrations"`` (learn from the first
    ``demonstrations`` demonstrated episodes alone, all by default, read open-world; the
    file's feasible graphs are then held out; ``biases``, a subset of :data:`BIASES`, are
    passed to :func:`~nsm_agent.symbolic.learner.search.learn_schema`). ``held_out`` graphs are verified after
    learning and the outcome is recorded in ``report.held_out``, never used to choose
    the domain. Raises :class:`~nsm_agent.symbolic.graph.GraphFormatError` for a
    malformed file and :class:`~nsm_agent.symbolic.learner.search.NoModelError` when no
    domain within the search limits explains the graphs (listing every attempt and
    failed verification).
    """
    if source not in SOURCES:
        raise ValueError(f"source must be one of {list(SOURCES)}, got {source!r}")
    if (demonstrations is not None or biases) and source != "demonstrations":
        raise ValueError("demonstrations= and biases= only apply to source='demonstrations'")
    unknown = sorted(set(biases) - set(BIASES))
    if unknown:
        raise ValueError(f"unknown biases {unknown}; choose from {list(BIASES)}")
    start = time.monotonic()
    config = config or LearnerConfig()
    report = LearningReport(graph_file=str(graph_file), config=asdict(config), source=source)
    feasible, demos = _read_graphs(graph_file, need_feasible=source == "feasible")
    report.timings["read_seconds"] = time.monotonic() - start
    if source == "feasible":
        domain, samples, training = _learn_and_verify(
            feasible, demos, config, report, start + time_limit, verify_time_limit
        )
        describe_samples = _graph_samples(find_valuation(domain, training, time_limit=verify_time_limit), training)
    else:
        demo = first_demonstrations(demos, demonstrations, graph_file)
        report.demonstrations = len({ep for e in demo.edges for ep in e.episodes})
        report.biases = [b for b in BIASES if b in biases]
        domain, samples = _learn_open_world(demo, config, report, start + time_limit, verify_time_limit)
        describe_samples = samples
        file_graphs = [HeldOutGraph(g, str(graph_file)) for g in feasible]
        held_out = [*largest_per_size(sorted(file_graphs, key=lambda h: -len(h.graph.nodes))).values(), *held_out]
    t0 = time.monotonic()
    grounder = Grounder.train(domain, samples)
    report.grounding_accuracy = {p.name: _accuracy(grounder, p.name, samples) for p in domain.predicates}
    report.timings["grounding_seconds"] = time.monotonic() - t0
    t0 = time.monotonic()
    report.meanings = [describe(p, describe_samples).sentence() for p in domain.predicates]
    report.timings["describe_seconds"] = time.monotonic() - t0
    report.roles = {a.name: asdict(a.roles) for a in domain.actions}
    t0 = time.monotonic()
    report.held_out = [check_held_out(domain, grounder, h, verify_time_limit) for h in held_out]
    report.timings["held_out_seconds"] = time.monotonic() - t0
    report.timings["total_seconds"] = time.monotonic() - start
    result = LearnedDomain(domain, grounder, report)
    if out_dir is not None:
        result.save(out_dir)
    return result


def _graph_samples(v: Valuation, graph: TransitionGraph) -> list[Sample]:
    """(poses, facts) of every node; only the objects of each node's scene."""
    out = []
    for n in graph.nodes:
        present = set(n.objects)
        facts = frozenset(f for f in v.state(n.index) if set(f[1:]) <= present)
        out.append(({o: n.objects[o] for o in v.objects if o in present}, facts))
    return out


def first_demonstrations(
    demos: Sequence[TransitionGraph], count: int | None, where: str | Path = "<file>"
) -> TransitionGraph:
    """The demonstration graph cut to its first ``count`` episodes (all: ``None``).

    Nodes are merged by observed state (each demonstration shows one edge), keeping only
    nodes the kept edges touch.
    """
    if not demos:
        raise GraphFormatError(f"{where}: no 'demonstrations' graph to learn from")
    demo = demos[0]
    episodes = sorted({ep for e in demo.edges for ep in e.episodes})
    if count is not None and not 1 <= count <= len(episodes):
        raise ValueError(f"demonstrations must be 1..{len(episodes)} (the file's episodes), got {count}")
    keep = set(episodes[:count] if count is not None else episodes)
    edges = []
    for e in demo.edges:
        eps = tuple(x for x in e.episodes if x in keep)
        if eps or (not e.episodes and count is None):
            edges.append(replace(e, episodes=eps))
    used = {i for e in edges for i in (e.source, e.target)}
    old = [n for n in demo.nodes if n.index in used]
    renumber = {n.index: k for k, n in enumerate(old)}
    nodes = [replace(n, index=renumber[n.index]) for n in old]
    edges = [replace(e, source=renumber[e.source], target=renumber[e.target]) for e in edges]
    name = demo.name if count is None else f"{demo.name}[:{count}]"
    return minimal_bisimulation(merge_observed(TransitionGraph(name, demo.kind, list(demo.objects), nodes, edges)))


def _learn_open_world(
    demo: TransitionGraph, config: LearnerConfig, report: LearningReport, deadline: float, verify_time_limit: float
) -> tuple[Domain, list[Sample]]:
    """The simplest domain under which every demonstrated edge is a ground action."""
    t0 = time.monotonic()
    try:
        model = learn_schema(
            demo, config, deadline=deadline, name=DOMAIN_NAME, open_world=True,
            geometric="geometric" in report.biases, specific="specific" in report.biases,
        )
    except NoModelError as exc:
        report.fallbacks.append(f"{demo}: {exc.reason or 'no model within the limits'} ({len(exc.attempts)} attempts)")
        raise
    report.attempts = [str(a) for a in model.attempts]
    report.timings[f"learn_seconds[{demo.name}]"] = time.monotonic() - t0
    t0 = time.monotonic()
    domain = infer_roles(model.domain, demo, model.valuation)
    v = find_valuation(domain, demo, partial=True, time_limit=verify_time_limit)
    report.checks = [
        GraphCheck(demo.name, len(demo.nodes), len(demo.edges), len(demo.objects), time.monotonic() - t0, True)
    ]
    report.timings[f"verify_seconds[{demo.name}]"] = time.monotonic() - t0
    _record_model(report, demo, model)
    return domain, _graph_samples(v, demo)


def _record_model(report, graph, model) -> None:
    """Note in ``report`` the graph the domain was learned on and the learner's model facts."""
    report.training_graph = graph.name
    report.training_size = (len(graph.nodes), len(graph.edges), len(graph.objects))
    report.hyperparameters = asdict(model.hyper)
    report.optimal, report.cost = model.optimal, model.cost
    report.equally_simple, report.canonical = model.equally_simple, model.canonical


def check_held_out(domain: Domain, grounder: Grounder, held: HeldOutGraph, time_limit: float) -> GraphCheck:
    """Verify ``domain`` on a held-out complete graph and say whether it is isomorphic.

    The verifier (ASP, domain fixed) looks for a valuation; independently the domain's
    state space is explored from the start state (the verifier's valuation of node 0,
    else the grounding of node 0's poses) and compared with the graph. Never raises on
    a mismatch: the outcome is the result.
    """
    g = held.graph
    t0 = time.monotonic()
    check = GraphCheck(
        g.name, len(g.nodes), len(g.edges), len(g.objects), 0.0, False, blocks=block_count(g), origin=held.origin
    )
    cap = 20 * len(g.nodes)
    try:
        v = find_valuation(domain, g, time_limit=time_limit)
        check.ok = True
        space = explore(domain, v.objects, v.fluents[0], v.statics, cap)
        check.isomorphic = matches(g, space, dict(enumerate(v.fluents)))
        if space.complete and not check.isomorphic:
            check.reason = (
                f"the verifier's valuation reproduces it, but from its start state the domain reaches "
                f"{len(space.states)} states and {len(space.edges)} transitions"
            )
    except VerificationError as exc:
        check.reason = exc.reason
        facts = grounder.ground(g.nodes[0].objects)
        statics = frozenset(f for f in facts if f[0] == DISTINCT or domain.predicate(f[0]).static)
        space = explore(domain, list(g.objects), facts - statics, statics, cap)
        check.isomorphic = False
    check.reachable_states = len(space.states) if space.complete else None
    check.reachable_edges = len(space.edges) if space.complete else None
    if not space.complete and not check.reason:
        check.reason = f"the domain reaches more than {cap} states"
    elif not space.complete:
        check.reason += f"; from the grounded start state the domain reaches more than {cap} states"
    elif check.ok is False:
        check.reason += (
            f"; from the grounded start state the domain reaches {len(space.states)} states and "
            f"{len(space.edges)} transitions (the graph: {len(g.nodes)} and {len(g.edges)})"
        )
    check.seconds = time.monotonic() - t0
    return check


def _read_graphs(
    graph_file: str | Path, need_feasible: bool = True
) -> tuple[list[TransitionGraph], list[TransitionGraph]]:
    """The file's feasible and demonstration graphs, each bisimulation-minimal."""
    data = read_node_transitions(graph_file)
    feasible = [minimal_bisimulation(g) for g in data.of_kind("feasible")]
    demos = [minimal_bisimulation(merge_observed(g)) for g in data.of_kind("demonstrations")]
    if not feasible and need_feasible:
        kinds = sorted({g.kind for g in data.graphs})
        raise GraphFormatError(
            f"{graph_file}: no 'feasible' graph (a complete state space), which the learner needs;"
            f" kinds present: {kinds}"
        )
    return feasible, demos


def _learn_and_verify(
    feasible: list[TransitionGraph],
    demos: list[TransitionGraph],
    config: LearnerConfig,
    report: LearningReport,
    deadline: float,
    verify_time_limit: float,
) -> tuple[Domain, list[Sample], TransitionGraph]:
    """Walk the training ladder until a learned domain passes every verification."""
    attempts: list[Attempt] = []
    for training in training_ladder(feasible):
        t0 = time.monotonic()
        try:
            model = learn_schema(training, config, deadline=deadline, name=DOMAIN_NAME)
        except NoModelError as exc:
            attempts += exc.attempts
            reason = exc.reason or "no model within the limits"
            report.fallbacks.append(f"{training}: {reason} ({len(exc.attempts)} attempts)")
            if exc.reason == TIME_OUT:
                break
            continue
        attempts += model.attempts
        report.attempts = [str(a) for a in attempts]
        report.timings[f"learn_seconds[{training.name}]"] = time.monotonic() - t0
        t0 = time.monotonic()
        try:
            fitted = find_valuation(model.domain, training, time_limit=verify_time_limit)
            domain = infer_roles(model.domain, training, fitted)
            samples, report.checks = _verify_all(domain, feasible, demos, verify_time_limit)
        except VerificationError as exc:
            report.fallbacks.append(f"learned on {training}, rejected: {exc}")
            continue
        finally:
            report.timings[f"verify_seconds[{training.name}]"] = time.monotonic() - t0
        _record_model(report, training, model)
        return domain, samples, training
    raise NoModelError(report.graph_file, attempts, "; ".join(report.fallbacks) or "no graph to learn on")


def _verify_all(
    domain: Domain, feasible: Sequence[TransitionGraph], demos: Sequence[TransitionGraph], time_limit: float
) -> tuple[list[Sample], list[GraphCheck]]:
    """Training samples from every node of every graph (raises VerificationError)."""
    valuations: dict[str, Valuation] = {}
    samples: list[Sample] = []
    checks = []
    for g in sorted(feasible, key=lambda g: (len(g.nodes), g.name)):
        t0 = time.monotonic()
        v = valuations[g.name] = find_valuation(domain, g, time_limit=time_limit)
        samples += [({o: n.objects[o] for o in v.objects}, v.state(n.index)) for n in g.nodes]
        checks.append(GraphCheck(g.name, len(g.nodes), len(g.edges), len(g.objects), time.monotonic() - t0, True))
    for g in demos:
        t0 = time.monotonic()
        samples += _demo_samples(domain, g, valuations.values())
        checks.append(GraphCheck(g.name, len(g.nodes), len(g.edges), len(g.objects), time.monotonic() - t0, True))
    return samples, checks


def _demo_samples(domain: Domain, demo: TransitionGraph, known: Iterable[Valuation]) -> list[Sample]:
    """Samples of a demonstration graph's nodes, after checking each demonstrated edge.

    Every demonstrated state should be a node of a feasible graph of the file (same id,
    same objects); it takes that graph's valuation, and every demonstrated transition
    must be a ground action of the domain between the two valuations.
    """
    by_id: dict[str, tuple[frozenset[Fact], frozenset[Fact], list[str]]] = {}
    for v in known:
        for i, node_id in enumerate(v.node_ids):
            by_id.setdefault(node_id, (v.fluents[i], v.statics, v.objects))
    unknown = [n.id for n in demo.nodes if n.id not in by_id]
    if unknown:
        raise VerificationError(
            demo.name, f"{len(unknown)} demonstrated states are in no feasible graph of the file (e.g. {unknown[0]})"
        )
    for e in demo.edges:
        before, statics, objects = by_id[demo.nodes[e.source].id]
        after = by_id[demo.nodes[e.target].id][0]
        if explains_transition(domain, objects, before, after, statics) is None:
            raise VerificationError(
                demo.name, f"no ground action leads from {demo.nodes[e.source].id} to {demo.nodes[e.target].id}"
            )
    samples = []
    for n in demo.nodes:
        fluents, statics, objects = by_id[n.id]
        missing = [o for o in objects if o not in n.objects]
        if missing:
            raise VerificationError(demo.name, f"node {n.id} has no poses for {missing}")
        samples.append(({o: n.objects[o] for o in objects}, fluents | statics))
    return samples


def _accuracy(grounder: Grounder, predicate: str, samples: Sequence[Sample]) -> float:
    agree = total = 0
    for poses, truth in samples:
        got = {f for f in grounder.ground(poses) if f[0] == predicate}
        want = {f for f in truth if f[0] == predicate}
        arity = grounder.domain.predicate(predicate).arity
        n = len(poses) ** arity
        agree += n - len(got ^ want)
        total += n
    return agree / total if total else 1.0


def render_report(learned: LearnedDomain) -> str:
    """``report.md``: what was learned, what it means, how it was checked, how long it took."""
    r, d = learned.report, learned.domain
    lines = [
        "# Learned domain",
        "",
        f"From `{r.graph_file}`; learned on `{r.training_graph}` ({r.training_size[0]} nodes, "
        f"{r.training_size[1]} edges, {r.training_size[2]} objects) with hyperparameters "
        + ", ".join(f"{k}={v}" for k, v in r.hyperparameters.items())
        + f"; model {'proven simplest' if r.optimal else 'best found in the time given (not proven simplest)'}.",
        "",
        _provenance(r),
        "",
        "## Predicates (meaning on the training graph)",
        "",
        *[f"- {m}" for m in r.meanings],
    ]
    if d.uses_distinct:
        lines.append(f"- `{DISTINCT}(x, y)` (static, added to every problem): x and y are different objects")
    lines += ["", "## Actions", ""]
    for a in d.actions:
        role = ", ".join(f"{k}: ?x{v}" for k, v in asdict(a.roles).items() if v is not None) or "none found"
        lines.append(f"- `{a.name}` ({a.arity} parameters; roles {role})")
        lines.append(f"  - pre: {', '.join(fact_str((x.predicate, *[f'?x{i}' for i in x.args])) for x in a.pre)}")
        lines.append(f"  - add: {', '.join(fact_str((x.predicate, *[f'?x{i}' for i in x.args])) for x in a.add)}")
        lines.append(f"  - del: {', '.join(fact_str((x.predicate, *[f'?x{i}' for i in x.args])) for x in a.delete)}")
        if a.distinct:
            lines.append(f"  - distinct: {', '.join(f'?x{i} ?x{j}' for i, j in a.distinct)}")
    lines += ["", "```pddl", learned.domain_pddl.rstrip(), "```", "", "## Verification", ""]
    lines += [
        f"- `{c.name}` ({c.nodes} nodes, {c.edges} edges, {c.objects} objects): reproduced in {c.seconds:.2f} s"
        for c in r.checks
    ]
    if r.fallbacks:
        lines += ["", "Fallbacks:", *[f"- {f}" for f in r.fallbacks]]
    if r.held_out:
        lines += [
            "",
            "## Held-out complete graphs (verified after learning, never used to choose the domain)",
            "",
            "| graph | blocks | nodes | edges | reproduced | isomorphic"
            " | reached from the start (states, transitions) | seconds | from |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for c in r.held_out:
            reached = f"{c.reachable_states}, {c.reachable_edges}" if c.reachable_states is not None else "capped"
            lines.append(
                f"| `{c.name}` | {c.blocks} | {c.nodes} | {c.edges} | {'yes' if c.ok else 'no'} | "
                f"{'yes' if c.isomorphic else 'no'} | {reached} | {c.seconds:.2f} | {c.origin} |"
            )
        lines += [f"- `{c.name}`: {c.reason}" for c in r.held_out if c.reason]
    lines += ["", "## Grounding (agreement with the valuations, all nodes)", ""]
    lines += [f"- `{k}`: {100 * v:.2f}%" for k, v in r.grounding_accuracy.items()]
    lines += ["", "## Search", "", *[f"- {a}" for a in r.attempts], "", "## Timing", ""]
    lines += [f"- {k}: {v:.2f} s" for k, v in r.timings.items()]
    return "\n".join(lines) + "\n"


def _provenance(r: LearningReport) -> str:
    """How the domain was chosen: source, reading of the graph, canonical choice."""
    if r.source == "demonstrations":
        what = (
            f"Learned from {r.demonstrations} demonstrations alone, read open-world: every demonstrated "
            "edge is a ground action, a ground action nobody demonstrated is \"not seen\", not \"impossible\"; "
            "the file's complete graphs were not used."
            + (f" Biases: {', '.join(r.biases)}." if r.biases else "")
        )
    else:
        what = "Learned from complete (feasible) graphs: a missing edge means \"not possible\"."
    if r.canonical:
        what += f" {r.equally_simple} equally simple domain(s) found; the canonical one was taken (reproducible)."
    else:
        what += (
            " Not all equally simple domains were enumerated in the time given:"
            " another run may spell it differently."
        )
    return what
