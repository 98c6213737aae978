"""Fail fast on a ``--scheduler`` address that is malformed, silent, or not a Dask scheduler.

Dask's own client waits without a limit on a peer that never greets, and logs
tracebacks for one that speaks another protocol. :func:`check_address` connects
first, with a timeout, reads the handshake a scheduler sends on accepting
(bounded in size) and refuses anything else in one line.
"""

from __future__ import annotations

import socket
import struct
from urllib.parse import urlsplit

from fieldkit.errors import ExecutorError

__all__ = ["check_address", "check_handshake", "MAX_HANDSHAKE_BYTES"]

#: Largest first frame a Dask scheduler's handshake may announce [bytes] (a real one is about 100 bytes).
MAX_HANDSHAKE_BYTES = 64 * 1024


def _recv_exactly(sock: socket.socket, n: int) -> bytes:
    data = b""
    while len(data) < n:
        chunk = sock.recv(n - len(data))
        if not chunk:
            raise ConnectionResetError("the connection was closed")
        data += chunk
    return data


def check_handshake(sock: socket.socket, address: str, timeout_s: float) -> None:
    """Read the greeting a Dask scheduler sends on every new connection, bounded in time and size.

    A scheduler writes its handshake (one small msgpack frame: compression,
    Python version, pickle protocol) as soon as it accepts. A listener that
    says nothing (an HTTP server waits for a request), or announces a frame of
    gigabytes, or sends something that is not a Dask handshake, is refused
    here in one line, before Dask's own client (which waits without a limit
    and logs tracebacks) talks to it.
    """
    from distributed.protocol import loads
    from distributed.protocol.utils import unpack_frames

    sock.settimeout(timeout_s)
    try:
        (size,) = struct.unpack("<Q", _recv_exactly(sock, 8))
        if size > MAX_HANDSHAKE_BYTES:
            raise ExecutorError(f"the peer at {address} is not a Dask scheduler: its first message announces "
                                f"{size} bytes (a scheduler's greeting is about 100)")
        handshake = loads(unpack_frames(_recv_exactly(sock, size)), deserialize=False)
    except TimeoutError:
        raise ExecutorError(f"the peer at {address} accepted the connection but sent no Dask greeting within "
                            f"{timeout_s:g} s: it is not a Dask scheduler (an HTTP or other service?)") from None
    except OSError as err:
        raise ExecutorError(f"the peer at {address} closed the connection before greeting like a Dask scheduler: "
                            f"{err.strerror or err}") from None
    except ExecutorError:
        raise
    except Exception:  # msgpack and frame errors: whatever the peer sent, it is not Dask's protocol
        handshake = None
    if not isinstance(handshake, dict) or "pickle-protocol" not in handshake:
        raise ExecutorError(f"the peer at {address} is not a Dask scheduler: its greeting is not Dask's handshake")


def check_address(address: str, timeout_s: float) -> None:
    """Fail fast (one line) when ``address`` is malformed, nothing listens there, or it is not a scheduler."""
    parts = urlsplit(address)
    if parts.scheme not in ("tcp", "tls") or not parts.hostname:
        raise ExecutorError(f"scheduler address {address!r} is not of the form tcp://HOST:PORT (or 'local')")
    try:
        port = parts.port
    except ValueError:
        port = None
    if port is None:
        raise ExecutorError(f"scheduler address {address!r} has no valid port (tcp://HOST:PORT, e.g. :8786)")
    try:
        sock = socket.create_connection((parts.hostname, port), timeout=timeout_s)
    except OSError as err:
        reason = err.strerror or type(err).__name__
        raise ExecutorError(f"cannot reach the Dask scheduler at {address}: {reason} (is `dask scheduler` "
                            "running there, and the port open?)") from None
    with sock:
        if parts.scheme == "tcp":  # a TLS peer greets only after the TLS handshake; Dask's timeout covers it
            check_handshake(sock, address, timeout_s)
