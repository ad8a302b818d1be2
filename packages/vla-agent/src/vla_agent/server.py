"""``vla-agent serve``: a LeRobot policy behind a websocket speaking openpi's policy protocol.

So a GPU machine runs the policy while another simulates, as the paper did with openpi's
``WebsocketPolicyServer``; the same protocol, so openpi's client and
:class:`~vla_agent.backends.openpi.OpenpiBackend` both talk to it (serialisation:
:mod:`vla_agent.protocol`, byte-compatible with ``openpi_client.msgpack_numpy``, which this
machine may not be able to install):

1. on connect the server sends its metadata: the backend's (policy type, parameters,
   chunk size, device) with the checkpoint's ``vla_conventions``;
2. each binary message is a request (:mod:`vla_agent.adapter`); the answer is
   ``{"actions": (H, 7) float32, "server_timing": {"infer_ms": ...}}``;
3. a request that fails is answered with the traceback as a text frame and the connection
   closed (code 1011), as openpi's server does.

Requests from all connections go through one lock: one policy, one inference at a time.
Each request is logged on one line (logger ``vla_agent.server``, level INFO: the client,
its request number and the inference time; a failed one at ERROR with its traceback).
The protocol has no authentication: ``vla-agent serve`` listens on 127.0.0.1 unless
``--host`` says otherwise.
"""

from __future__ import annotations

import logging
import threading
import time
import traceback
from typing import Any

import numpy as np

__all__ = ["PolicyServer", "check_port_free"]

log = logging.getLogger(__name__)


class PolicyServer:
    """Serve ``backend`` (anything with ``metadata`` and ``infer(request)``) on ``host:port``."""

    def __init__(self, backend: Any, host: str = "127.0.0.1", port: int = 8000):
        from websockets.sync.server import serve

        from vla_agent import protocol

        self.backend = backend
        self._msgpack = protocol
        self._lock = threading.Lock()
        self._server = serve(self._handle, host, port, compression=None, max_size=None)
        self.host, self.port = self._server.socket.getsockname()[:2]
        self._thread: threading.Thread | None = None
        self.requests = 0

    def _handle(self, conn: Any) -> None:
        from websockets.exceptions import ConnectionClosed

        packer = self._msgpack.Packer()
        conn.send(packer.pack(self.backend.metadata))
        while True:
            try:
                message = conn.recv()
            except ConnectionClosed:
                return
            try:
                request = self._msgpack.unpackb(message)
                t0 = time.perf_counter()
                with self._lock:
                    actions = self.backend.infer(request)
                    self.requests += 1
                infer_ms = 1000 * (time.perf_counter() - t0)
                log.info("request %d from %s: %.0f ms", self.requests, _peer(conn), infer_ms)
                answer = {"actions": np.asarray(actions, np.float32), "server_timing": {"infer_ms": infer_ms}}
                conn.send(packer.pack(answer))
            except ConnectionClosed:
                return
            except Exception:
                log.exception("request from %s failed", _peer(conn))
                conn.send(traceback.format_exc())
                conn.close(code=1011, reason="Internal server error. Traceback included in previous frame.")
                return

    def serve_forever(self) -> None:
        """Serve until :meth:`shutdown` (or Ctrl-C)."""
        self._server.serve_forever()

    def start(self) -> PolicyServer:
        """Serve in a background thread (returns at once)."""
        self._thread = threading.Thread(target=self._server.serve_forever, name="vla-policy-server", daemon=True)
        self._thread.start()
        return self

    def shutdown(self) -> None:
        self._server.shutdown()
        if self._thread is not None:
            self._thread.join(timeout=10)

    def __enter__(self) -> PolicyServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.shutdown()


def _peer(conn: Any) -> str:
    address = getattr(conn, "remote_address", None)
    return f"{address[0]}:{address[1]}" if isinstance(address, tuple) and len(address) >= 2 else "a client"


def check_port_free(host: str, port: int) -> None:
    """``OSError`` naming ``host:port`` if a server cannot listen there (in use, no such address)."""
    import socket

    if port == 0:
        return  # any free port
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as e:
        raise OSError(f"cannot listen on {host}:{port}: {e.strerror}") from None
    family, kind, proto, _, address = infos[0]
    with socket.socket(family, kind, proto) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the websockets server binds
        try:
            probe.bind(address)
        except OSError as e:
            raise OSError(f"cannot listen on {host}:{port}: {e.strerror} (another server there? pick --port)") from None
