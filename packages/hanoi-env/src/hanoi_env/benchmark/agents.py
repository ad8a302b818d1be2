"""The agent protocol, agent discovery, and the two agents hanoi-env ships.

## Protocol (structural: no base class to inherit)

An agent is any object with::

    reset(observation, info) -> None     # once per episode, after env.reset
    act(observation) -> action           # every control step; action: 7 floats in [-1, 1]

A *planner-guided* agent (``planner_guided = True``) instead has
``act(observation, command) -> action``: ``command`` is the current sub-task command
(``"Pick the blue block."``, ``"Place the blue block on the red block."``, ...) of an
optimal plan. The harness gives the first command at the start and the next one only
once the evaluation detector has seen the current one done, as in the paper's PG-VLA.

``info`` is what the task statement gives (:data:`PUBLIC_INFO_KEYS`): ``task``,
``prompt``, ``blocks`` (ids, names, colours, sizes), ``goal`` and ``episode_seed``. The
start configuration (``initial``) and anything else the env's reset info holds are the
simulator's knowledge, not the task's: only ``privileged`` agents get the whole reset info
(:func:`agent_reset_info`); an image-based agent must see where the blocks are. Agents
never see the step info (the detector): the harness keeps it.

Optional class (or instance) attributes declare what an agent needs:

- ``privileged`` (default False): reads true block poses (``block_pos``, ``block_quat``,
  ``blocks_present``) and the whole reset info (``initial`` included). Only then is the
  env made with ``obs_mode="state"``; every report row of such an agent says
  "(privileged)". Real agents are evaluated with ``obs_mode="rgb"``.
- ``cameras`` (default both ``("agentview_image", "wrist_image")``): the image keys it
  reads; ``()`` for none (the env then renders nothing, which is much faster). The
  observation passed to the agent holds exactly these keys, ``state``, and the
  privileged keys when privileged.
- ``planner_guided`` (default False): see above.
- ``label``: display name in reports (default: the registered name).
- ``availability()`` (a classmethod or staticmethod): ``None`` when the agent can run
  here, else the reason it cannot (e.g. "no trained artifacts; run `nsm-agent train`").
  ``--agent-opt`` options whose names it takes as parameters are passed to it (so an
  agent can check the ``model`` directory it was given).
- ``close()``: called once when the harness is done with the agent.
- ``episode_record()``: called after each episode; a JSON-serialisable value stored as
  the episode row's ``agent_record`` (e.g. the NSM agent's plans and replans).
- ``agent_config`` (on the built object): a JSON-serialisable mapping, the agent's full
  effective configuration; ``model_digest``: a string digest of its model files. Both are
  recorded in the results header (:mod:`hanoi_env.benchmark.run.provenance`), and ``--resume``
  refuses to mix rows of another configuration or model without ``--allow-mixed``.

One agent object plays all episodes of a run in its process (``reset`` starts each), so
load models in ``__init__``. An exception from ``reset``/``act``, or an action that is not
7 finite numbers, ends the episode as ``agent_error`` (message and traceback recorded);
the run goes on.

## Discovery

Agent packages register a class or factory in the ``hanoi_env.agents`` entry-point group::

    [project.entry-points."hanoi_env.agents"]
    nsm = "nsm_agent.agent:NSMAgent"

``hanoi-bench run --agent nsm`` then builds it with the ``--agent-opt KEY=VALUE``
options as keyword arguments. A key may be dotted (``recovery.max_recoveries=0``: each
segment an identifier); it is passed as is (``factory(**{"recovery.max_recoveries": 0})``),
so only a factory taking ``**kwargs`` accepts it. An agent that rejects an option raises;
its message (which should list the valid keys) is shown on one line. ``--agent
package.module:Class`` runs an unregistered one.
A name registered by several packages is never silently taken by one of them: the
built-in ``scripted``/``random`` keep their names and the others become
``<package>/<name>``; see :func:`installed_agents` (``hanoi-bench agents`` says so).
"""

from __future__ import annotations

import importlib
import importlib.metadata as metadata
import inspect
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from hanoi_env.benchmark.errors import (
    AgentLoadError,
    AgentProtocolError,
    AgentUnavailableError,
    BenchmarkError,
    UnknownAgentError,
)
from hanoi_env.spec import CAMERA_KEYS

__all__ = [
    "ALL_CAMERAS",
    "ENTRY_POINT_GROUP",
    "PRIVILEGED_KEYS",
    "PUBLIC_INFO_KEYS",
    "Agent",
    "AgentRef",
    "AgentRequirements",
    "InstalledAgent",
    "PlannerGuidedAgent",
    "RandomAgent",
    "ScriptedAgent",
    "agent_reset_info",
    "installed_agents",
    "resolve_agent",
]

ENTRY_POINT_GROUP = "hanoi_env.agents"
ALL_CAMERAS: tuple[str, ...] = CAMERA_KEYS  # the env's image keys (hanoi_env.spec)
PRIVILEGED_KEYS: tuple[str, ...] = ("block_pos", "block_quat", "blocks_present")
PUBLIC_INFO_KEYS: tuple[str, ...] = ("task", "prompt", "blocks", "goal")  # + episode_seed


def agent_reset_info(info: Mapping[str, Any], episode_seed: int, privileged: bool) -> dict[str, Any]:
    """What an agent's ``reset`` gets: the task statement and ``episode_seed``; privileged: all reset info."""
    given = dict(info) if privileged else {k: info[k] for k in PUBLIC_INFO_KEYS if k in info}
    return {**given, "episode_seed": episode_seed}


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


@runtime_checkable
class Agent(Protocol):
    """An agent acting from observations only."""

    def reset(self, observation: Mapping[str, np.ndarray], info: Mapping[str, Any]) -> None: ...

    def act(self, observation: Mapping[str, np.ndarray]) -> np.ndarray: ...


@runtime_checkable
class PlannerGuidedAgent(Protocol):
    """An agent that also receives the current sub-task command (``planner_guided = True``)."""

    planner_guided: bool

    def reset(self, observation: Mapping[str, np.ndarray], info: Mapping[str, Any]) -> None: ...

    def act(self, observation: Mapping[str, np.ndarray], command: str | None) -> np.ndarray: ...


@dataclass(frozen=True)
class AgentRequirements:
    """What an agent declares it needs (see the module docstring)."""

    privileged: bool = False
    cameras: tuple[str, ...] = ALL_CAMERAS
    planner_guided: bool = False

    def __post_init__(self) -> None:
        unknown = [c for c in self.cameras if c not in ALL_CAMERAS]
        if unknown:
            raise AgentProtocolError(
                f"agent declares unknown camera(s) {unknown}; valid camera keys are {list(ALL_CAMERAS)}"
            )

    @classmethod
    def of(cls, agent: Any) -> AgentRequirements:
        """Read the declarations of an agent class, factory or instance."""
        cameras = getattr(agent, "cameras", ALL_CAMERAS)
        if isinstance(cameras, str):
            cameras = (cameras,)
        try:
            cams = tuple(c for c in ALL_CAMERAS if c in tuple(cameras))
            extra = [c for c in tuple(cameras) if c not in ALL_CAMERAS]
        except TypeError as err:
            raise AgentProtocolError(
                f"agent attribute `cameras` must be a tuple of camera keys, got {cameras!r}"
            ) from err
        if extra:
            raise AgentProtocolError(
                f"agent declares unknown camera(s) {extra}; valid camera keys are {list(ALL_CAMERAS)}"
            )
        return cls(
            privileged=bool(getattr(agent, "privileged", False)),
            cameras=cams,
            planner_guided=bool(getattr(agent, "planner_guided", False)),
        )

    @property
    def obs_mode(self) -> str:
        """``"rgb"`` (the evaluation mode) for real agents; for privileged ones ``"state"``, or
        ``"rgb+state"`` when they also declare cameras."""
        if not self.privileged:
            return "rgb"
        return "rgb+state" if self.cameras else "state"

    def observation_keys(self) -> tuple[str, ...]:
        """The observation keys the agent is given."""
        return (*self.cameras, "state", *(PRIVILEGED_KEYS if self.privileged else ()))

    def to_dict(self) -> dict[str, Any]:
        return {"privileged": self.privileged, "cameras": list(self.cameras), "planner_guided": self.planner_guided}


def unknown_options(factory: Any, options: Mapping[str, Any] | None) -> tuple[list[str], list[str]]:
    """The ``options`` keys ``factory`` does not take, and the ones it does (both empty when it
    takes ``**kwargs`` or its signature cannot be read: the agent checks them itself)."""
    try:
        params = inspect.signature(factory).parameters
    except (TypeError, ValueError):
        return [], []
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return [], []
    valid = [n for n, p in params.items() if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    return [k for k in dict(options or {}) if k not in valid], sorted(valid)


def _options_text(unknown: list[str], valid: list[str]) -> str:
    return f"{', '.join(map(repr, unknown))}; valid options: {', '.join(valid) or 'none'}"


def _availability(factory: Any, options: Mapping[str, Any] | None = None) -> str | None:
    """``factory.availability()``; options it names as parameters (e.g. ``model``) are passed on.
    An option the factory does not take is the reason, with the ones it does take."""
    unknown, valid = unknown_options(factory, options)
    if unknown:
        return f"unknown option{'s' if len(unknown) > 1 else ''} {_options_text(unknown, valid)}"
    check = getattr(factory, "availability", None)
    if check is None:
        return None
    try:
        try:
            params = inspect.signature(check).parameters
        except (TypeError, ValueError):
            params = {}
        kwargs = {k: v for k, v in dict(options or {}).items() if k in params}
        reason = check(**kwargs)
    except Exception as err:  # an availability check that crashes means "cannot run"
        return f"availability check failed: {type(err).__name__}: {err}"
    return None if reason is None else str(reason)


@dataclass(frozen=True)
class AgentRef:
    """A picklable reference to an agent: a name, its ``module:attribute`` target and options.

    Worker processes and Ray actors rebuild the agent from this.
    """

    name: str
    target: str
    options: Mapping[str, Any] = field(default_factory=dict)
    distribution: str | None = None  # "nsm-agent 0.1.0" for entry points

    def load_factory(self) -> Callable[..., Any]:
        module_name, _, attr = self.target.partition(":")
        if not module_name or not attr:
            raise AgentLoadError(f"agent target {self.target!r} is not of the form 'package.module:Attribute'")
        try:
            obj: Any = importlib.import_module(module_name)
            for part in attr.split("."):
                obj = getattr(obj, part)
        except Exception as err:
            raise AgentLoadError(
                f"cannot load agent {self.name!r} from {self.target!r}: {type(err).__name__}: {err}"
            ) from err
        if not callable(obj):
            raise AgentLoadError(f"agent {self.name!r} ({self.target}) is not a class or factory")
        return obj

    def requirements(self) -> AgentRequirements:
        return AgentRequirements.of(self.load_factory())

    def label(self) -> str:
        """Display name for reports: ``label`` attribute or the name, "(privileged)" when it is."""
        factory = self.load_factory()
        base = str(getattr(factory, "label", None) or self.name)
        return f"{base} (privileged)" if AgentRequirements.of(factory).privileged else base

    def availability(self) -> str | None:
        return _availability(self.load_factory(), self.options)

    def build(self) -> Any:
        """Build the agent and check it follows the protocol."""
        factory = self.load_factory()
        unknown, valid = unknown_options(factory, self.options)
        if unknown:
            raise AgentLoadError(f"agent {self.name!r} ({self.target}) does not take the option(s) "
                                 f"{_options_text(unknown, valid)}")
        reason = _availability(factory, self.options)
        if reason is not None:
            raise AgentUnavailableError(f"agent {self.name!r} cannot run here: {reason}")
        try:
            agent = factory(**dict(self.options))
        except BenchmarkError as err:
            if "\n" not in str(err):
                raise
            try:  # the agent's own typed error: keep its type, on one line
                flat = type(err)(_one_line(str(err)))
            except TypeError:
                flat = AgentLoadError(f"agent {self.name!r}: {_one_line(str(err))}")
            raise flat from err
        except Exception as err:  # the agent's own __init__ failed: name it and the exception
            raise AgentLoadError(
                f"cannot build agent {self.name!r} ({self.target}) with options {dict(self.options)}: "
                f"{type(err).__name__}: {_one_line(str(err))}"
            ) from err
        check_agent(agent, self.name)
        declared = AgentRequirements.of(factory)
        if AgentRequirements.of(agent) != declared:
            raise AgentProtocolError(
                f"agent {self.name!r}: the instance declares {AgentRequirements.of(agent)} but its "
                f"class/factory declares {declared}; declare requirements as class attributes"
            )
        return agent

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "target": self.target,
            "options": dict(self.options),
            "distribution": self.distribution,
        }


def check_agent(agent: Any, name: str) -> None:
    """Raise :class:`AgentProtocolError` unless ``agent`` has callable ``reset`` and ``act``."""
    for method in ("reset", "act"):
        if not callable(getattr(agent, method, None)):
            raise AgentProtocolError(
                f"agent {name!r} ({type(agent).__name__}) has no {method}() method; an agent needs "
                "reset(observation, info) and act(observation) (planner-guided: act(observation, command))"
            )
    try:
        params = inspect.signature(agent.act).parameters
    except (TypeError, ValueError):
        return
    positional = [p for p in params.values() if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    varargs = any(p.kind is p.VAR_POSITIONAL for p in params.values())
    needed = 2 if AgentRequirements.of(agent).planner_guided else 1
    if not varargs and len(positional) < needed:
        what = "act(observation, command)" if needed == 2 else "act(observation)"
        raise AgentProtocolError(f"agent {name!r}: act() must accept {what}")


@dataclass(frozen=True)
class InstalledAgent:
    """One entry of the ``hanoi_env.agents`` group.

    ``note`` says when another package registered the same name (see :func:`installed_agents`).
    """

    name: str
    target: str
    distribution: str | None
    note: str | None = None

    def ref(self, options: Mapping[str, Any] | None = None) -> AgentRef:
        return AgentRef(self.name, self.target, dict(options or {}), self.distribution)


BUILTIN_PREFIX = "hanoi_env.benchmark.agents:"  # targets of the agents hanoi-env ships


def _package(entry: InstalledAgent) -> str:
    return (entry.distribution or "unknown").split(" ", 1)[0].lower()


def installed_agents() -> dict[str, InstalledAgent]:
    """Agents registered in the ``hanoi_env.agents`` entry-point group, by name.

    A name registered by more than one package never silently picks one: a built-in agent
    (``scripted``, ``random``) keeps its name and the others are listed as
    ``<package>/<name>`` (e.g. ``evil-agents/random``); without a built-in, every one of
    them is qualified so and the bare name is refused (:func:`resolve_agent` lists them).
    Each such entry's ``note`` says so, and ``hanoi-bench agents`` prints it.
    """
    by_name: dict[str, list[InstalledAgent]] = {}
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        dist = getattr(ep, "dist", None)
        label = f"{dist.name} {dist.version}" if dist is not None else None
        entries = by_name.setdefault(ep.name, [])
        if not any(e.target == ep.value and e.distribution == label for e in entries):  # the same one twice
            entries.append(InstalledAgent(ep.name, ep.value, label))
    found: dict[str, InstalledAgent] = {}
    for name, entries in by_name.items():
        if len(entries) == 1:
            found[name] = entries[0]
            continue
        keep = next((e for e in entries if e.target.startswith(BUILTIN_PREFIX)), None)
        qualified = [f"{_package(e)}/{name}" for e in entries if e is not keep]
        for e, q in zip([e for e in entries if e is not keep], qualified, strict=True):
            owner = "the built-in agent" if keep is not None else "another package"
            found[q] = InstalledAgent(q, e.target, e.distribution,
                                      f"registers the name {name!r}, which {owner} also uses: run it as {q!r}")
        if keep is not None:
            found[name] = InstalledAgent(name, keep.target, keep.distribution,
                                         f"{', '.join(qualified)} also register(s) {name!r}; the built-in keeps "
                                         "the name")
    return dict(sorted(found.items()))


def resolve_agent(spec: str, options: Mapping[str, Any] | None = None) -> AgentRef:
    """An :class:`AgentRef` for an installed agent name or a ``module:Attribute`` target."""
    agents = installed_agents()
    if spec in agents:
        return agents[spec].ref(options)
    if ":" in spec:
        ref = AgentRef(spec, spec, dict(options or {}), None)
        ref.load_factory()  # fail now, with the import error
        return ref
    claims = [n for n in agents if n.endswith(f"/{spec}")]
    if claims:
        raise UnknownAgentError(
            f"agent name {spec!r} is registered by several packages ({ENTRY_POINT_GROUP} entry points): "
            f"pass one of {', '.join(claims)}"
        )
    listing = ", ".join(agents) or "none"
    raise UnknownAgentError(
        f"unknown agent {spec!r}; installed agents ({ENTRY_POINT_GROUP} entry points): {listing}. "
        "Pass an installed name, or package.module:Class for an unregistered agent."
    )


# -- the agents hanoi-env ships ---------------------------------------------------------------


class ScriptedAgent:
    """The scripted expert (:class:`hanoi_env.expert.ScriptedExpert`) as an agent.

    PRIVILEGED: it reads the true block poses, so it is a reference (an upper bound on
    what the controller can do), not an agent comparable to image-based ones. Reports
    label it "scripted (privileged)". Keyword options are :class:`ExpertConfig` fields.
    """

    privileged = True
    cameras: tuple[str, ...] = ()
    planner_guided = False
    label = "scripted"

    def __init__(self, **expert_config: Any) -> None:
        from hanoi_env.expert import ExpertConfig

        try:
            self._config = ExpertConfig(**expert_config)
        except TypeError as err:
            raise AgentLoadError(f"scripted agent: {err}") from err
        self._expert = None

    def reset(self, observation: Mapping[str, np.ndarray], info: Mapping[str, Any]) -> None:
        from hanoi_env.expert import ScriptedExpert

        self._expert = ScriptedExpert.from_reset_info(info, self._config)

    def act(self, observation: Mapping[str, np.ndarray]) -> np.ndarray:
        if self._expert is None:
            raise RuntimeError("ScriptedAgent.act() before reset()")
        return self._expert.act(observation)


class RandomAgent:
    """Uniformly random actions in ``[-1, 1]^7`` (a floor for every metric).

    Seeded from the episode seed (or ``seed=`` plus the episode seed), so runs repeat.
    Reads no camera, so its env renders nothing.
    """

    privileged = False
    cameras: tuple[str, ...] = ()
    planner_guided = False
    label = "random"

    def __init__(self, seed: int = 0) -> None:
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise AgentLoadError(f"random agent: seed must be an integer, got {seed!r}")
        self._seed = seed
        self._rng = np.random.default_rng(seed)

    def reset(self, observation: Mapping[str, np.ndarray], info: Mapping[str, Any]) -> None:
        self._rng = np.random.default_rng([self._seed, int(info.get("episode_seed", 0))])

    def act(self, observation: Mapping[str, np.ndarray]) -> np.ndarray:
        return self._rng.uniform(-1.0, 1.0, 7).astype(np.float32)
