"""openpi's policy wire format: msgpack with numpy arrays, as ``openpi_client.msgpack_numpy`` encodes it.

Why here and not ``openpi_client.msgpack_numpy``: openpi-client 0.1.2 requires numpy<2,
while LeRobot 0.4.4 installed with its dependencies brings numpy 2 (through rerun-sdk), so
a machine that serves a LeRobot policy may not be able to install openpi-client. The
server (:mod:`vla_agent.server`) therefore uses this module, which writes the same bytes
(tests/vla_agent/test_serve_and_openpi.py compares them): an array is the map
``{b"__ndarray__": True, b"data": <raw bytes>, b"dtype": <dtype.str>, b"shape": <shape>}``,
a numpy scalar ``{b"__npgeneric__": True, b"data": <Python value>, b"dtype": <dtype.str>}``;
object, void and complex dtypes are refused (no pickle). The client side
(:mod:`vla_agent.backends.openpi`) is openpi-client itself.
"""

from __future__ import annotations

from typing import Any

import msgpack
import numpy as np

__all__ = ["Packer", "packb", "unpackb"]


def _encode(obj: Any) -> Any:
    if isinstance(obj, np.ndarray | np.generic) and obj.dtype.kind in "VOc":
        raise ValueError(f"arrays of dtype {obj.dtype} cannot be sent (object, void and complex are refused)")
    if isinstance(obj, np.ndarray):
        return {b"__ndarray__": True, b"data": obj.tobytes(), b"dtype": obj.dtype.str, b"shape": obj.shape}
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    return obj


def _decode(obj: dict) -> Any:
    if b"__ndarray__" in obj:
        return np.ndarray(buffer=obj[b"data"], dtype=np.dtype(obj[b"dtype"]), shape=obj[b"shape"])
    if b"__npgeneric__" in obj:
        return np.dtype(obj[b"dtype"]).type(obj[b"data"])
    return obj


def Packer() -> msgpack.Packer:
    """A reusable packer (one per connection)."""
    return msgpack.Packer(default=_encode)


def packb(obj: Any) -> bytes:
    return msgpack.packb(obj, default=_encode)


def unpackb(data: bytes) -> Any:
    return msgpack.unpackb(data, object_hook=_decode)
