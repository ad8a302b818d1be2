"""Typed errors of the VLM planners (``vla-agent plan`` prints the message and exits 2)."""

from __future__ import annotations

__all__ = [
    "AnswerError",
    "BackendConfigError",
    "PlannerError",
    "QuerySetError",
    "ServerUnreachableError",
]


class PlannerError(Exception):
    """A problem with what the user asked for (a bad option, a query folder, a model directory)."""


class QuerySetError(PlannerError):
    """A query folder without a readable manifest, or with a missing image (named)."""


class BackendConfigError(PlannerError):
    """A backend that cannot start: unknown backend, missing API key, no model directory, missing package."""


class ServerUnreachableError(PlannerError):
    """No connection to the chat-completions server after the retries (the run stops; rows so far are kept)."""


class AnswerError(Exception):
    """One query got no usable answer; it becomes a row with an ``error`` (verdict unparseable), the run goes on.

    ``kind`` is one of ``rate_limited``, ``http_error``, ``timeout``, ``empty``, ``non_text``,
    ``bad_response``, ``image``, ``generation``. ``latency_s`` is the time of the request
    that was answered (an empty or non-text answer), None when none was.
    """

    def __init__(self, message: str, kind: str, attempts: int = 1, latency_s: float | None = None) -> None:
        super().__init__(message)
        self.kind = kind
        self.attempts = attempts
        self.latency_s = latency_s
