"""Remote backend: a policy server speaking openpi's protocol, through ``openpi-client``.

The protocol (openpi's ``WebsocketPolicyServer`` and ``vla-agent serve``): on connect the
server sends a metadata dict; each request is an observation dict, the answer a dict with
``actions`` (H x action_dim); msgpack with numpy arrays (``openpi_client.msgpack_numpy``);
a server error comes back as a text frame. Any openpi server (pi0, pi0-FAST, pi05) works;
its checkpoint's conventions are in the metadata when ``vla-agent serve`` runs it
(``vla_conventions``), otherwise the agent's options state them.

``openpi_client.WebsocketClientPolicy`` connects once, with websockets' own timeout, and
has no retry; :func:`connect` first probes the TCP port with ``timeout_s`` per try,
``retries`` tries ``retry_delay_s`` apart, and raises :class:`ServerUnreachableError`
naming the address and how to start a server.
"""

from __future__ import annotations

import socket
import time
from typing import Any

import numpy as np

__all__ = ["OpenpiBackend", "ServerUnreachableError", "parse_address", "probe"]


class ServerUnreachableError(ConnectionError):
    """No openpi policy server answers at the address."""


def parse_address(address: str) -> tuple[str, int]:
    """``HOST:PORT`` (or ``ws://HOST:PORT``) as (host, port)."""
    text = str(address).strip()
    for prefix in ("ws://", "wss://"):
        if text.startswith(prefix):
            text = text[len(prefix):]
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"server address must be HOST:PORT (e.g. 127.0.0.1:8000), got {address!r}")
    return host, int(port)


def probe(host: str, port: int, timeout_s: float) -> str | None:
    """None when something accepts TCP connections at host:port within ``timeout_s``, else the reason."""
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return None
    except OSError as err:
        return f"{type(err).__name__}: {err}"


def _unreachable(host: str, port: int, tries: int, reason: str) -> ServerUnreachableError:
    return ServerUnreachableError(
        f"no openpi policy server at ws://{host}:{port} after {tries} tries ({reason}); start one with "
        f"`vla-agent serve --policy DIR --port {port}` or openpi's `scripts/serve_policy.py`, or fix the address"
    )


class OpenpiBackend:
    """A remote policy through ``openpi_client.websocket_client_policy.WebsocketClientPolicy``."""

    name = "openpi"

    def __init__(self, address: str, timeout_s: float = 10.0, retries: int = 3, retry_delay_s: float = 1.0):
        if timeout_s <= 0 or retries < 1 or retry_delay_s < 0:
            raise ValueError(
                f"need timeout_s > 0, retries >= 1, retry_delay_s >= 0; got {timeout_s}, {retries}, {retry_delay_s}"
            )
        from openpi_client.websocket_client_policy import WebsocketClientPolicy

        self.host, self.port = parse_address(address)
        reason = "not tried"
        for attempt in range(1, retries + 1):
            reason = probe(self.host, self.port, timeout_s)
            if reason is None:
                try:
                    self._client = WebsocketClientPolicy(self.host, self.port)
                    break
                except (OSError, TimeoutError, EOFError) as err:
                    reason = f"{type(err).__name__}: {err}"
                except Exception as err:  # websockets' handshake errors (InvalidHandshake, ...)
                    reason = f"{type(err).__name__}: {err}"
            if attempt < retries:
                time.sleep(retry_delay_s)
        else:
            raise _unreachable(self.host, self.port, retries, reason)
        self.server_metadata: dict[str, Any] = dict(self._client.get_server_metadata() or {})
        self.last_infer_seconds = 0.0
        self.last_server_ms: float | None = None

    @property
    def metadata(self) -> dict[str, Any]:
        return {"backend": "openpi", "address": f"{self.host}:{self.port}", "server": self.server_metadata}

    def reset(self, seed: int | None = None) -> None:
        self._client.reset()

    def infer(self, request: dict[str, Any]) -> np.ndarray:
        """The action chunk the server returns for ``request`` (raises on a server error)."""
        t0 = time.perf_counter()
        try:
            result = self._client.infer(request)
        except RuntimeError:
            raise
        except Exception as err:  # the connection dropped mid-episode
            raise ServerUnreachableError(
                f"the openpi policy server at ws://{self.host}:{self.port} went away: {type(err).__name__}: {err}"
            ) from err
        self.last_infer_seconds = time.perf_counter() - t0
        if not isinstance(result, dict) or "actions" not in result:
            keys = sorted(result) if isinstance(result, dict) else ""
            raise ValueError(f"the server's answer has no 'actions': {type(result).__name__} {keys}")
        timing = result.get("server_timing") or {}
        self.last_server_ms = timing.get("infer_ms") if isinstance(timing, dict) else None
        return np.asarray(result["actions"])

    def close(self) -> None:
        ws = getattr(self._client, "_ws", None)
        if ws is not None:
            ws.close()
