"""An OpenAI-compatible chat-completions client (stdlib only): hosted models or a local server.

``POST {base_url}/chat/completions`` with one user message whose content is the prompt
(``{"type": "text"}``) followed by the initial and the goal image, each an
``{"type": "image_url", "image_url": {"url": "data:image/png;base64,..."}}`` part, as the
OpenAI API, vLLM (``vllm serve Qwen/Qwen2.5-VL-7B-Instruct``) and Ollama
(``http://localhost:11434/v1``) take them. The answer is ``choices[0].message.content``
(a string, or a list of parts whose ``text`` parts are joined).

- The API key comes from the environment variable ``api_key_env`` (default
  ``OPENAI_API_KEY``), sent as ``Authorization: Bearer``; it is required for
  ``api.openai.com`` and optional elsewhere (local servers).
- Each request has a ``timeout`` (seconds). 429, 408, 409 and 5xx answers, and failed
  connections, are retried up to ``retries`` times with exponential backoff
  (``backoff`` x 2^k seconds, at most ``max_wait``), honouring the server's
  ``Retry-After`` (seconds or an HTTP date) and ``retry-after-ms`` headers (also capped by
  ``max_wait``).
- After the retries: a connection that never opened raises
  :class:`ServerUnreachableError` (the run stops: the server is down or the URL wrong);
  anything else (still rate limited, an HTTP error, a timeout, an empty or non-text
  answer, a body that is not a chat completion) raises :class:`AnswerError`, which the
  run records as that query's error row.
"""

from __future__ import annotations

import base64
import email.utils
import json
import os
import socket
import time
import urllib.error
import urllib.request
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

from vla_agent.planners.errors import AnswerError, BackendConfigError, ServerUnreachableError

__all__ = ["Answer", "OpenAIChatBackend"]

RETRY_STATUSES = frozenset({408, 409, 429, 500, 502, 503, 504})
DEFAULT_BASE_URL = "https://api.openai.com/v1"


@dataclass
class Answer:
    """A model's answer: its text and what the backend recorded about the request."""

    text: str
    attempts: int = 1
    latency_s: float = 0.0  # the answered request (or the local generation) alone
    meta: dict[str, Any] = field(default_factory=dict)


def _data_url(path: Path) -> str:
    try:
        data = Path(path).read_bytes()
    except OSError as err:
        raise AnswerError(f"cannot read image {path}: {err.strerror or err}", "image") from err
    mime = "image/jpeg" if Path(path).suffix.lower() in (".jpg", ".jpeg") else "image/png"
    return f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"


def _retry_after(headers: Mapping[str, str] | None) -> float | None:
    """Seconds the server asks to wait (``retry-after-ms``, ``Retry-After`` seconds or HTTP date)."""
    if not headers:
        return None
    ms = headers.get("retry-after-ms")
    if ms:
        try:
            return max(0.0, float(ms) / 1000.0)
        except ValueError:
            pass
    value = headers.get("Retry-After")
    if not value:
        return None
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    return max(0.0, when.timestamp() - time.time())


def _server_message(body: bytes) -> str:
    text = body.decode("utf-8", "replace").strip()
    try:
        doc = json.loads(text)
        err = doc.get("error") if isinstance(doc, dict) else None
        if isinstance(err, dict) and err.get("message"):
            return str(err["message"])
        if isinstance(err, str):
            return err
    except json.JSONDecodeError:
        pass
    return text[:300] or "(no body)"


def _answer_text(doc: Any) -> tuple[str, dict[str, Any]]:
    """The text of a chat-completion body; :class:`AnswerError` (empty / non_text / bad_response) otherwise."""
    if not isinstance(doc, dict) or not isinstance(doc.get("choices"), list):
        raise AnswerError(f"the server's answer is not a chat completion (no 'choices'): {json.dumps(doc)[:200]}",
                          "bad_response")
    if not doc["choices"]:
        raise AnswerError("the server answered with no choices", "empty")
    choice = doc["choices"][0]
    message = choice.get("message") if isinstance(choice, dict) else None
    if not isinstance(message, dict):
        raise AnswerError(f"the first choice has no message: {json.dumps(choice)[:200]}", "bad_response")
    meta = {"finish_reason": choice.get("finish_reason"), "model": doc.get("model"), "usage": doc.get("usage"),
            "response_id": doc.get("id")}
    content = message.get("content")
    if isinstance(content, list):
        texts = [p.get("text") for p in content if isinstance(p, dict) and p.get("type") in ("text", "output_text")]
        kinds = sorted({str(p.get("type")) if isinstance(p, dict) else type(p).__name__ for p in content})
        if content and not any(isinstance(t, str) for t in texts):
            raise AnswerError(f"the answer has no text part (content parts: {kinds})", "non_text")
        content = "".join(t for t in texts if isinstance(t, str))
    if content is None or (isinstance(content, str) and not content.strip()):
        refusal = message.get("refusal")
        if refusal:
            raise AnswerError(f"the model refused: {refusal}", "non_text")
        if message.get("tool_calls"):
            raise AnswerError("the answer is a tool call, not text", "non_text")
        why = f" (finish_reason {choice.get('finish_reason')!r})" if choice.get("finish_reason") else ""
        raise AnswerError(f"the model's answer is empty{why}", "empty")
    if not isinstance(content, str):
        raise AnswerError(f"the answer's content is not text: {type(content).__name__} {json.dumps(content)[:120]}",
                          "non_text")
    return content, meta


class OpenAIChatBackend:
    """Chat completions over HTTP (see the module docstring)."""

    local = False

    def __init__(self, model: str, base_url: str = DEFAULT_BASE_URL, *, api_key_env: str = "OPENAI_API_KEY",
                 timeout: float = 300.0, retries: int = 4, backoff: float = 2.0, max_wait: float = 120.0,
                 extra_body: Mapping[str, Any] | None = None) -> None:
        if not model:
            raise BackendConfigError("the openai backend needs --model (e.g. gpt-5, or the name a local server serves)")
        url = urlparse(base_url)
        if url.scheme not in ("http", "https") or not url.netloc:
            raise BackendConfigError(f"--base-url {base_url!r} is not an http(s) URL (e.g. {DEFAULT_BASE_URL}, "
                                     "http://localhost:8000/v1 for vLLM, http://localhost:11434/v1 for Ollama)")
        if timeout <= 0 or retries < 0 or backoff < 0 or max_wait < 0:
            raise BackendConfigError("timeout must be > 0 and retries, backoff and max_wait >= 0")
        self.model = model
        self.base_url = base_url.rstrip("/")
        self.endpoint = f"{self.base_url}/chat/completions"
        self.api_key_env = api_key_env
        self.api_key = os.environ.get(api_key_env) or None
        if self.api_key is None and url.hostname == "api.openai.com":
            raise BackendConfigError(f"${api_key_env} is not set: the OpenAI API needs a key"
                                     f" (export {api_key_env}=...; a local server needs none: give its --base-url)")
        self.timeout, self.retries = float(timeout), int(retries)
        self.backoff, self.max_wait = float(backoff), float(max_wait)
        reserved = {"model", "messages"} & set(extra_body or {})
        if reserved:
            raise BackendConfigError(f"--extra-body may not set {sorted(reserved)} (the backend sends them)")
        self.extra_body = dict(extra_body or {})

    def describe(self) -> dict[str, Any]:
        return {"backend": "openai", "model": self.model, "base_url": self.base_url, "timeout_s": self.timeout,
                "retries": self.retries, "api_key_env": self.api_key_env if self.api_key else None,
                "extra_body": self.extra_body or None}

    def request_body(self, prompt: str, images: Sequence[Path]) -> dict[str, Any]:
        content: list[dict[str, Any]] = [{"type": "text", "text": prompt}]
        content += [{"type": "image_url", "image_url": {"url": _data_url(p)}} for p in images]
        return {"model": self.model, "messages": [{"role": "user", "content": content}], **self.extra_body}

    def _wait(self, attempt: int, headers: Mapping[str, str] | None) -> float:
        asked = _retry_after(headers)
        wait = asked if asked is not None else self.backoff * (2 ** attempt)
        return min(wait, self.max_wait)

    def generate(self, prompt: str, images: Sequence[Path]) -> Answer:
        """One answer, after retries (see the module docstring for what raises what)."""
        data = json.dumps(self.request_body(prompt, images)).encode()
        headers = {"Content-Type": "application/json", "Accept": "application/json"}
        if self.api_key:
            headers["Authorization"] = f"Bearer {self.api_key}"
        last = ""
        retry_headers: Mapping[str, str] | None = None
        for attempt in range(self.retries + 1):
            if attempt:
                time.sleep(self._wait(attempt - 1, retry_headers))
                retry_headers = None
            req = urllib.request.Request(self.endpoint, data=data, headers=headers, method="POST")
            t0 = time.perf_counter()
            final = attempt == self.retries
            try:
                with urllib.request.urlopen(req, timeout=self.timeout) as resp:
                    body = resp.read()
                latency = time.perf_counter() - t0
            except urllib.error.HTTPError as err:
                last = f"HTTP {err.code} from {self.endpoint}: {_server_message(err.read() or b'')}"
                if err.code in RETRY_STATUSES and not final:
                    retry_headers = err.headers
                    continue
                kind = "rate_limited" if err.code == 429 else "http_error"
                raise AnswerError(f"{last} (after {attempt + 1} attempt(s))", kind, attempt + 1) from None
            except OSError as err:  # URLError, timeouts, refused or dropped connections
                reason = err.reason if isinstance(err, urllib.error.URLError) else err
                if isinstance(reason, TimeoutError):
                    last, kind = f"no answer from {self.endpoint} within {self.timeout:g} s", "timeout"
                elif isinstance(reason, ConnectionRefusedError | socket.gaierror) or (
                        isinstance(err, urllib.error.URLError) and not isinstance(reason, OSError)):
                    last, kind = f"cannot reach {self.endpoint}: {reason}", "unreachable"
                else:
                    last, kind = f"the connection to {self.endpoint} failed: {reason!r}", "http_error"
                if not final:
                    continue
                if kind == "unreachable":
                    raise ServerUnreachableError(
                        f"{last} (after {attempt + 1} attempt(s)); is the server running at {self.base_url}? "
                        "(e.g. `vllm serve Qwen/Qwen2.5-VL-7B-Instruct --port 8000`, or `ollama serve`)") from None
                raise AnswerError(f"{last} (after {attempt + 1} attempt(s))", kind, attempt + 1) from None
            try:
                doc = json.loads(body)
            except json.JSONDecodeError:
                raise AnswerError(f"the server's answer is not JSON: {body[:200]!r}", "bad_response",
                                  attempt + 1, latency) from None
            try:
                text, meta = _answer_text(doc)
            except AnswerError as err:
                err.attempts, err.latency_s = attempt + 1, latency
                raise
            return Answer(text, attempt + 1, latency, meta)
        raise AssertionError("unreachable: the loop returns or raises")  # pragma: no cover
