"""`vla-agent serve` on loopback, driven by openpi-client; the openpi backend's errors."""

import re
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("openpi_client")

from vla_agent.backends.openpi import OpenpiBackend, ServerUnreachableError, parse_address


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_server_is_a_clear_error_after_retries():
    port = _closed_port()
    t0 = time.perf_counter()
    with pytest.raises(ServerUnreachableError,
                       match=rf"no openpi policy server at ws://127.0.0.1:{port} after 2 tries.*vla-agent serve"):
        OpenpiBackend(f"127.0.0.1:{port}", timeout_s=0.5, retries=2, retry_delay_s=0.1)
    assert time.perf_counter() - t0 < 5


def test_availability_names_the_missing_server_or_checkpoint(monkeypatch):
    from vla_agent.agent import VLAEndToEnd

    monkeypatch.delenv("VLA_AGENT_POLICY", raising=False)
    monkeypatch.delenv("VLA_AGENT_SERVER", raising=False)
    assert "no checkpoint and no server" in VLAEndToEnd.availability()
    port = _closed_port()
    assert f"no policy server at 127.0.0.1:{port}" in VLAEndToEnd.availability(server=f"127.0.0.1:{port}")
    assert "policy directory" in VLAEndToEnd.availability(policy="/nonexistent/policy")


def test_wire_format_is_openpi_clients_byte_for_byte():
    from openpi_client import msgpack_numpy

    from vla_agent import protocol

    msg = {"actions": np.arange(14, dtype=np.float32).reshape(2, 7), "prompt": "Pick the red block.",
           "server_timing": {"infer_ms": np.float64(1.5)}, "image": np.zeros((2, 2, 3), np.uint8)}
    ours = protocol.packb(msg)
    assert ours == msgpack_numpy.packb(msg) == protocol.Packer().pack(msg)
    back = msgpack_numpy.unpackb(ours)
    assert np.array_equal(back["actions"], msg["actions"]) and back["actions"].dtype == np.float32
    again = protocol.unpackb(msgpack_numpy.packb(msg))
    assert np.array_equal(again["image"], msg["image"]) and again["server_timing"]["infer_ms"] == 1.5
    with pytest.raises(ValueError, match="cannot be sent"):
        protocol.packb({"x": np.array([object()])})


@pytest.mark.parametrize("bad", ["localhost", "host:port", ":80", "h:70000"])
def test_bad_addresses(bad):
    with pytest.raises(ValueError, match="HOST:PORT"):
        parse_address(bad)


@pytest.fixture
def served(tiny_policy):
    """`vla-agent serve --policy tiny_policy --port 0` in a subprocess; yields its port."""
    proc = subprocess.Popen([sys.executable, "-m", "vla_agent.cli", "serve", "--policy", str(tiny_policy),
                             "--port", "0", "--host", "127.0.0.1"], stderr=subprocess.PIPE, text=True)
    try:
        port = None
        for line in proc.stderr:  # type: ignore[union-attr]
            m = re.search(r"on ws://127\.0\.0\.1:(\d+)", line)
            if m:
                port = int(m.group(1))
                break
        assert port is not None, "the server never said where it listens"
        yield port
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def _request():
    rng = np.random.default_rng(2)
    img = rng.integers(0, 255, (224, 224, 3), dtype=np.uint8)
    return {"observation/image": img, "observation/wrist_image": img, "observation/state": np.zeros(8, np.float32),
            "prompt": "Pick the blue block."}


def test_openpi_client_talks_to_vla_agent_serve(served):
    from openpi_client.websocket_client_policy import WebsocketClientPolicy

    client = WebsocketClientPolicy("127.0.0.1", served)
    meta = client.get_server_metadata()
    assert meta["policy_type"] == "smolvla" and meta["vla_conventions"]["mode"] == "pg"
    result = client.infer(_request())
    assert result["actions"].shape == (10, 7) and result["server_timing"]["infer_ms"] > 0
    with pytest.raises(RuntimeError, match="Error in inference server"):
        client.infer({"observation/state": np.zeros(8, np.float32)})  # no images: the server's traceback comes back


def test_agent_over_the_openpi_backend_uses_the_servers_conventions(served):
    from vla_agent.agent import VLAPlannerGuided
    from vla_agent.conventions import ConventionError

    with pytest.raises(ConventionError, match="trained with image convention 'upright', but 'openpi'"):
        VLAPlannerGuided(server=f"127.0.0.1:{served}", image="openpi")
    agent = VLAPlannerGuided(server=f"127.0.0.1:{served}")
    obs = {"agentview_image": np.zeros((256, 256, 3), np.uint8), "wrist_image": np.zeros((256, 256, 3), np.uint8),
           "state": np.zeros(8)}
    agent.reset(obs, {"episode_seed": 0})
    actions = [agent.act(obs, "Pick the blue block.") for _ in range(12)]
    assert all(a.shape == (7,) for a in actions)
    assert agent.episode_record()["inferences"] == 2  # chunks of 10
    agent.close()


def test_serve_listens_on_this_machine_only_by_default():
    from vla_agent.cli import _parser

    args = _parser().parse_args(["serve", "--policy", "p"])
    assert args.host == "127.0.0.1"


def test_serve_on_a_port_in_use_fails_before_loading(tiny_policy):
    import socket
    import time

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "vla_agent.cli", "serve", "--policy", str(tiny_policy), "--port",
                            str(port)], capture_output=True, text=True, timeout=120)
        elapsed = time.monotonic() - t0
    assert r.returncode == 2 and f"cannot listen on 127.0.0.1:{port}" in r.stderr and "Traceback" not in r.stderr
    assert "serving" not in r.stderr and elapsed < 30  # refused before the model was loaded


def test_serve_logs_one_line_per_request(tiny_policy, caplog):
    import logging

    from openpi_client.websocket_client_policy import WebsocketClientPolicy

    from vla_agent.backends.lerobot import LeRobotBackend
    from vla_agent.server import PolicyServer

    backend = LeRobotBackend(tiny_policy)
    with caplog.at_level(logging.INFO, logger="vla_agent.server"), PolicyServer(backend, port=0) as server:
        client = WebsocketClientPolicy("127.0.0.1", server.port)
        client.infer(_request())
        client.infer(_request())
    lines = [r.getMessage() for r in caplog.records if r.name == "vla_agent.server"]
    assert len(lines) == 2 and lines[0].startswith("request 1 from 127.0.0.1:") and lines[1].startswith("request 2")
