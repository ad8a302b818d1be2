"""VLM planners (the paper's Tables III and IV): a plan per query of image pairs, with its cost.

``vla-agent plan --backend openai|transformers --queries DIR --out plans.jsonl`` reads a
query folder written by ``hanoi-bench plan-queries`` (:mod:`vla_agent.planners.queries`),
sends each query's prompt (:mod:`vla_agent.planners.prompt`, versioned) and its initial and
goal images to a backend, and writes one row per query in the plans format that
``hanoi-bench plans`` classifies (:mod:`vla_agent.planners.run`), with latency and, for local
models, energy per query (:mod:`vla_agent.planners.energy`). Backends:
:class:`~vla_agent.planners.openai_chat.OpenAIChatBackend` (any OpenAI-compatible
chat-completions server: the OpenAI API, vLLM, Ollama) and
:class:`~vla_agent.planners.local_vlm.LocalVLMBackend` (a transformers model directory).
Nothing here imports hanoi-env.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

__all__ = [
    "PROMPTS",
    "PROMPT_VERSION",
    "AnswerError",
    "BackendConfigError",
    "LocalVLMBackend",
    "OpenAIChatBackend",
    "PlannerError",
    "QuerySetError",
    "ServerUnreachableError",
    "build_prompt",
    "load_queries",
    "plan_queries",
]

_EXPORTS = {
    "PROMPTS": "vla_agent.planners.prompt", "PROMPT_VERSION": "vla_agent.planners.prompt",
    "build_prompt": "vla_agent.planners.prompt", "load_queries": "vla_agent.planners.queries",
    "plan_queries": "vla_agent.planners.run", "OpenAIChatBackend": "vla_agent.planners.openai_chat",
    "LocalVLMBackend": "vla_agent.planners.local_vlm", **{n: "vla_agent.planners.errors" for n in (
        "AnswerError", "BackendConfigError", "PlannerError", "QuerySetError", "ServerUnreachableError")},
}


def __getattr__(name: str) -> Any:  # lazy: the transformers backend imports torch only when used
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'vla_agent.planners' has no attribute {name!r}")
