"""Loopback ports for the processes and sockets a test starts, that no one else is handed.

``bind(("127.0.0.1", 0))`` then close (what :func:`companion.control.procs.free_port` does for
``companion sim``) leaves a race: until the process that is given the port binds it, the kernel
may hand the same port to anyone else who asks for an ephemeral one, and on a machine running two
pytest-xdist workers, each starting stacks of three processes, that happens (a simulator and a
companion that never hear each other). The tests' ports come from outside the kernel's ephemeral
range (``/proc/sys/net/ipv4/ip_local_port_range``, 32768-60999 on Linux by default), from a block
of their own for each xdist worker, handed out in turn and never twice in a session: nothing
else on the machine is handed them by the kernel, and two workers never share one. Each is
checked free (bound once) before it is returned.
"""

from __future__ import annotations

import itertools
import os
import re
import socket

__all__ = ["free_port", "free_tcp_port", "free_udp_port"]

_FIRST_PORT = 20000  # below the ephemeral range, above the well-known and most service ports
_BLOCK = 3000  # ports per xdist worker: gw0 20000-22999, gw1 23000-25999, ...
_N_BLOCKS = 4
_next = itertools.count()


def _worker_index() -> int:
    match = re.fullmatch(r"gw(\d+)", os.environ.get("PYTEST_XDIST_WORKER", "gw0"))
    return int(match.group(1)) % _N_BLOCKS if match else 0


def _bindable(port: int, kind: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A port of this worker's block, free on 127.0.0.1 now (TCP by default, UDP with
    SOCK_DGRAM), not handed out before in this session."""
    start = _FIRST_PORT + _BLOCK * _worker_index()
    for _ in range(_BLOCK):
        port = start + next(_next) % _BLOCK
        if _bindable(port, kind):
            return port
    raise RuntimeError(f"no free port in {start}..{start + _BLOCK - 1} on 127.0.0.1")


def free_udp_port() -> int:
    """A UDP port for a test (MAVLink links)."""
    return free_port(socket.SOCK_DGRAM)


def free_tcp_port() -> int:
    """A TCP port for a test (Zenoh ``tcp/127.0.0.1:<port>`` endpoints)."""
    return free_port(socket.SOCK_STREAM)
