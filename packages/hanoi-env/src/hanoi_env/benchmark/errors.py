"""Typed errors of the benchmark harness.

Every error a user can cause (bad agent name, bad setting or protocol, a results file
that does not match, results of two evaluation protocols mixed, a malformed plans file)
is a :class:`BenchmarkError`; ``hanoi-bench`` prints its message and exits with status 2.
Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

__all__ = [
    "AgentLoadError",
    "AgentProtocolError",
    "AgentUnavailableError",
    "BenchmarkError",
    "PlanFileError",
    "ProtocolMismatchError",
    "ProvenanceMismatchError",
    "ResultsExistError",
    "ResultsFormatError",
    "ResultsVersionError",
    "ResumeMismatchError",
    "UnknownAgentError",
    "UnknownProtocolError",
    "UnknownSettingError",
    "UsageError",
]


class BenchmarkError(Exception):
    """A problem with what the user asked for; the CLI exits with ``exit_code``."""

    exit_code = 2


class UsageError(BenchmarkError):
    """Options that are each valid but do not go together, or a value out of range."""


class UnknownAgentError(BenchmarkError):
    """No installed agent has this name (the message lists the installed ones)."""


class AgentLoadError(BenchmarkError):
    """An agent's entry point or ``module:attribute`` target could not be imported or built."""


class AgentProtocolError(BenchmarkError):
    """An agent object lacks ``reset``/``act`` or declares its requirements wrongly."""


class AgentUnavailableError(BenchmarkError):
    """The agent is installed but says it cannot run here (e.g. no trained artifacts)."""


class UnknownSettingError(BenchmarkError):
    """No benchmark setting (or start mode) has this name."""


class UnknownProtocolError(BenchmarkError):
    """No evaluation protocol has this name (the message lists them)."""


class ResultsFormatError(BenchmarkError):
    """A file is not a hanoi-bench results file, or is malformed."""


class ResultsVersionError(ResultsFormatError):
    """A results file written by another format version (or another hanoi-env version)."""


class ResultsExistError(BenchmarkError):
    """The results file exists and neither ``--resume`` nor ``--overwrite`` was given."""


class ResumeMismatchError(BenchmarkError):
    """``--resume`` on a results file recorded with different agent, setting, seeds or env."""


class ProvenanceMismatchError(ResumeMismatchError):
    """An agent whose code commit, model digest or configuration differs from the results file's
    (``--resume`` without ``--allow-mixed``), or a worker that built another agent than the run's."""


class ProtocolMismatchError(BenchmarkError):
    """Results of one evaluation protocol resumed or reported together with another's."""


class PlanFileError(BenchmarkError):
    """A plans file line is not valid JSON or lacks ``planner``/``initial``/``goal``/``plan``."""
