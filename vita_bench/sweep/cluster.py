"""Before a sweep submits anything: the Ray cluster must answer, and its nodes must be able to run a job.

Without these checks ``--address HOST:PORT`` with nothing there retried forever (Ray's warnings only),
and a job asking for more than any node has (``--gpus-per-job 1`` on a machine without a GPU) waited
forever as an infeasible request. Both are one line and exit 2, within :data:`CONNECT_TIMEOUT_S`.

A local instance started for one sweep gets a token of its own (:func:`local_instance_token`): Ray
would otherwise create ``~/.ray/auth_token``, a file outside every path the user gave.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import socket
from collections.abc import Iterator

from vita_bench.errors import UsageError

CONNECT_TIMEOUT_S = 10.0
"""How long the cluster's address may take to accept a connection."""

RAY_TOKEN_SETTINGS = ("RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH", "RAY_AUTH_MODE")
"""The environment through which a user chooses Ray's authentication; any of them set is left alone."""


@contextlib.contextmanager
def local_instance_token() -> Iterator[None]:
    """While a local instance starts, hand Ray a fresh token through the environment, which its raylet and
    workers inherit, so that it writes no token file; the environment is restored afterwards."""
    if any(os.environ.get(name) for name in RAY_TOKEN_SETTINGS):
        yield
        return
    os.environ["RAY_AUTH_TOKEN"] = secrets.token_hex(32)
    try:
        yield
    finally:
        os.environ.pop("RAY_AUTH_TOKEN", None)


def host_and_port(address: str) -> tuple[str, int] | None:
    """``HOST:PORT`` (or ``ray://HOST:PORT``) of a Ray address; ``None`` for ``auto`` (Ray finds the
    cluster of this machine itself, and says so at once when there is none)."""
    text = address.strip()
    if text == "auto":
        return None
    text = text.removeprefix("ray://")
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise UsageError(f"bad Ray address {address!r}: expected HOST:PORT (e.g. 10.0.0.1:6379), ray://HOST:PORT or auto")
    return host.strip("[]"), int(port)


HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])
"""A client's HTTP/2 connection preface and an empty SETTINGS frame (RFC 9113, 3.4); Ray's GCS and
client servers speak gRPC, which is HTTP/2, and answer it with a SETTINGS frame of their own."""
SETTINGS_FRAME = 4


def check_reachable(address: str, timeout: float = CONNECT_TIMEOUT_S) -> None:
    """Refuse, in one line, an address where nothing accepts a connection within ``timeout`` seconds, or
    where what accepts it does not answer as a gRPC server within that time (``ray.init`` would wait there
    forever). A hand-written probe: grpcio is not among Ray's dependencies any more."""
    target = host_and_port(address)
    if target is None:
        return
    hint = "start the cluster (`ray start --head`) or leave --address and RAY_ADDRESS unset for a local instance"
    try:
        conn = socket.create_connection(target, timeout=timeout)
    except OSError as exc:
        reason = "no answer" if isinstance(exc, TimeoutError) else (exc.strerror or type(exc).__name__).lower()
        raise UsageError(f"cannot reach Ray at {address}: nothing accepts a connection there within {timeout:g} s "
                         f"({reason}); {hint}") from None
    with conn:
        if _first_frame_type(conn) != SETTINGS_FRAME:
            raise UsageError(f"cannot reach Ray at {address}: something accepts connections there but does not "
                             f"answer as Ray (a gRPC server) within {timeout:g} s; check the port (the head's GCS "
                             f"port, 6379 by default), or {hint}")


def _first_frame_type(conn: socket.socket) -> int | None:
    """The type of the first HTTP/2 frame the server sends after our preface; ``None`` if none comes."""
    head = b""
    try:
        conn.sendall(HTTP2_PREFACE)
        while len(head) < 9:  # a frame header: length (3 bytes), type, flags, stream id (4)
            chunk = conn.recv(9 - len(head))
            if not chunk:
                return None
            head += chunk
    except OSError:  # a timeout or a reset: no answer
        return None
    return head[3]


def check_feasible(cpus: float, gpus: float) -> None:
    """Refuse a job that no alive node of the connected cluster can ever run (it would wait forever)."""
    import ray

    nodes = [node.get("Resources", {}) for node in ray.nodes() if node.get("Alive")]
    if any(res.get("CPU", 0.0) >= cpus and res.get("GPU", 0.0) >= gpus for res in nodes):
        return
    best_cpu = max((res.get("CPU", 0.0) for res in nodes), default=0.0)
    best_gpu = max((res.get("GPU", 0.0) for res in nodes), default=0.0)
    raise UsageError(f"each job asks for {cpus:g} CPUs and {gpus:g} GPUs (--cpus-per-job, --gpus-per-job), but no node "
                     f"of the Ray cluster has that ({len(nodes)} nodes; at most {best_cpu:g} CPUs and {best_gpu:g} GPUs "
                     "on one): no job could start; ask for less or add a node that has it")
