"""One time-limited clingo run through the Python API."""

from __future__ import annotations

import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import clingo

ENCODING_DIR = Path(__file__).parent / "encoding"

Status = Literal["optimal", "sat", "unsat", "timeout"]


def available_threads() -> int:
    """The CPU cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


@dataclass
class SolveOutcome:
    """How a run ended and its best model (``symbols`` is empty without a model)."""

    status: Status
    symbols: list[clingo.Symbol] = field(default_factory=list)
    cost: list[int] = field(default_factory=list)
    seconds: float = 0.0
    ground_seconds: float = 0.0
    first_model_seconds: float | None = None
    optimal_models: list[list[clingo.Symbol]] = field(default_factory=list)
    """With ``project``: every optimal model, projected, once each."""
    enumerated: bool = False
    """With ``project``: whether ``optimal_models`` is complete (the enumeration finished)."""

    @property
    def has_model(self) -> bool:
        return self.status in ("optimal", "sat")


def solve(
    encodings: Sequence[str],
    facts: str,
    constants: Mapping[str, int] | None = None,
    *,
    time_limit: float,
    optimise: bool = False,
    optimise_time: float = 0.0,
    threads: int | None = None,
    configuration: str = "auto",
    seed: int = 0,
    project: Sequence[str] = (),
    options: Sequence[str] = (),
) -> SolveOutcome:
    """Ground ``encodings`` (file names under ``encoding/``) with ``facts`` and solve.

    ``time_limit`` bounds the time to the first model (grounding of these small
    programs is not interruptible and is counted in it). Stops at the first model
    unless ``optimise``; then keeps improving for at most ``optimise_time`` more seconds.
    ``seed`` fixes clingo's random choices; ``options`` are further clingo options. With
    ``project`` (predicate signatures such as ``"pre/4"``) and ``optimise``, the run goes on
    after the optimum is proven and collects every optimal model projected onto those
    predicates (``optimal_models``), within the same ``optimise_time``; ``enumerated`` says
    whether it got all of them, so a caller can choose among equally good models by a rule
    of its own instead of taking whichever a thread found first.
    """
    start = time.monotonic()
    threads = threads or available_threads()
    args = [f"-c {k}={v}" for k, v in (constants or {}).items()]
    args += [
        f"--parallel-mode={threads}",
        f"--configuration={configuration}",
        f"--seed={seed}",
        *options,
    ]
    enumerate_optimal = bool(project) and optimise
    if enumerate_optimal:
        args += ["--opt-mode=optN", "--project=project", "--models=0"]
    else:
        args.append("--opt-mode=opt" if optimise else "--opt-mode=ignore")
    ctl = clingo.Control(args, logger=lambda _code, _msg: None, message_limit=0)
    for name in encodings:
        ctl.load(str(ENCODING_DIR / name))
    ctl.add("base", [], facts + "".join(f"\n#project {sig}." for sig in project if enumerate_optimal))
    ctl.ground([("base", [])])
    ground_seconds = time.monotonic() - start
    deadline = start + time_limit
    outcome = SolveOutcome(status="timeout", ground_seconds=ground_seconds)
    finished = proven = False
    seen: set[frozenset[clingo.Symbol]] = set()
    projected = {tuple(sig.split("/")) for sig in project}
    with ctl.solve(yield_=True, async_=True) as handle:
        while True:
            handle.resume()
            if not handle.wait(max(0.0, deadline - time.monotonic())):
                break
            model = handle.model()
            if model is None:
                finished = True
                break
            outcome.symbols = list(model.symbols(shown=True))
            outcome.cost = list(model.cost)
            outcome.status = "sat"
            if outcome.first_model_seconds is None:
                outcome.first_model_seconds = time.monotonic() - start
                deadline = time.monotonic() + optimise_time
            if not optimise:
                break
            if model.optimality_proven:
                proven = True
                if not enumerate_optimal:
                    break
                key = frozenset(
                    s for s in outcome.symbols if (s.name, str(len(s.arguments))) in projected
                )
                if key not in seen:
                    seen.add(key)
                    outcome.optimal_models.append(outcome.symbols)
        if not finished:
            handle.cancel()
        result = handle.get()
    if outcome.has_model:
        if optimise and (proven or (finished and not result.interrupted)):
            outcome.status = "optimal"
        outcome.enumerated = enumerate_optimal and finished and not result.interrupted
    elif finished and result.unsatisfiable:
        outcome.status = "unsat"
    outcome.seconds = time.monotonic() - start
    return outcome
