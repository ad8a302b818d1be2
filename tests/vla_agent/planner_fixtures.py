"""Helpers for the VLM planner tests: a query folder written by hand (the documented format,
docs/formats/plan_queries.md) and a loopback chat-completions server.

Neither needs hanoi-env: vla-agent's tests run where vla-agent is installed alone.
"""

from __future__ import annotations

import base64
import json
import threading
import time
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

TOWER = {"left": [3, 2, 1], "middle": [], "right": []}
GOAL = {"left": [], "middle": [], "right": [3, 2, 1]}
# an optimal plan of TOWER -> GOAL in the paper's command formats
OPTIMAL = "\n".join([
    "Pick the blue block.", "Place the blue block in the right area.",
    "Pick the red block.", "Place the red block in the middle area.",
    "Pick the blue block.", "Place the blue block on the red block.",
    "Pick the green block.", "Place the green block in the right area.",
    "Pick the blue block.", "Place the blue block in the left area.",
    "Pick the red block.", "Place the red block on the green block.",
    "Pick the blue block.", "Place the blue block on the red block.",
])


def write_query_set(root: Path, n: int = 3, size: int = 32) -> Path:
    """``n`` queries (TOWER -> GOAL) with distinct PNG images, in the plan-queries layout."""
    from PIL import Image

    (root / "images").mkdir(parents=True, exist_ok=True)
    queries = []
    for i in range(n):
        qid = f"q{i}"
        for kind, shade in (("initial", 40 * i), ("goal", 40 * i + 20)):
            Image.new("RGB", (size, size), (shade, 100, 200)).save(root / "images" / f"{qid}_{kind}.png")
        queries.append({"id": qid, "group": "brg", "blocks": [1, 2, 3], "initial": TOWER, "goal": GOAL,
                        "optimal_moves": 7, "initial_image": f"images/{qid}_initial.png",
                        "goal_image": f"images/{qid}_goal.png", "initial_seed": 2 * i, "goal_seed": 2 * i + 1})
    manifest = {"format": "hanoi-plan-queries", "version": 1, "set": "paper", "camera": "agentview",
                "image_size": [size, size], "orientation": "upright",
                "palette": [{"id": b, "colour": c}
                            for b, c in enumerate(("blue", "red", "green", "yellow", "purple"), 1)],
                "queries": queries}
    (root / "manifest.json").write_text(json.dumps(manifest))
    return root


Reply = tuple[int, dict[str, str], Any]  # status, headers, JSON body (or bytes)


def completion(content: Any, **message: Any) -> dict[str, Any]:
    return {"id": "chatcmpl-1", "object": "chat.completion", "model": "loopback",
            "choices": [{"index": 0, "finish_reason": "stop",
                         "message": {"role": "assistant", "content": content, **message}}],
            "usage": {"prompt_tokens": 10, "completion_tokens": 5, "total_tokens": 15}}


class ChatServer:
    """``POST /v1/chat/completions`` on 127.0.0.1: ``reply(request_body, n)`` decides each answer.

    Every request is checked to be a chat completion with text and image parts; the
    bodies, headers and arrival times are kept in ``requests``.
    """

    def __init__(self, reply: Callable[[dict[str, Any], int], Reply]) -> None:
        self.reply = reply
        self.requests: list[dict[str, Any]] = []
        self.lock = threading.Lock()
        server = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:
                length = int(self.headers.get("Content-Length", 0))
                body = json.loads(self.rfile.read(length))
                with server.lock:
                    n = len(server.requests)
                    server.requests.append({"path": self.path, "body": body, "headers": dict(self.headers),
                                            "t": time.monotonic()})
                if self.path != "/v1/chat/completions":
                    status, headers, payload = 404, {}, {"error": {"message": f"no route {self.path}"}}
                else:
                    status, headers, payload = server.reply(body, n)
                if callable(payload):
                    payload = payload()
                data = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                for k, v in headers.items():
                    self.send_header(k, v)
                self.end_headers()
                self.wfile.write(data)

            def log_message(self, *args: Any) -> None:
                pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.port = self.httpd.server_address[1]
        self.base_url = f"http://127.0.0.1:{self.port}/v1"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    def __enter__(self) -> ChatServer:
        self.thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


def images_of(body: dict[str, Any]) -> list[bytes]:
    """The decoded images of a chat request (checks the content parts' shape)."""
    (message,) = body["messages"]
    assert message["role"] == "user"
    parts = message["content"]
    assert parts[0]["type"] == "text" and parts[0]["text"]
    out = []
    for part in parts[1:]:
        assert part["type"] == "image_url"
        url = part["image_url"]["url"]
        assert url.startswith("data:image/png;base64,")
        out.append(base64.b64decode(url.split(",", 1)[1]))
    return out
