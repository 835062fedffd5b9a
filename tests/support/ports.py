"""Free loopback ports for the processes and sockets a test starts.

One helper: :func:`companion.control.procs.free_port`, which ``companion fly`` uses to start its
own stack, re-exported with its UDP and TCP spellings. A port is free when asked; a test binds it
soon after (the usual race of ``bind(0)``, accepted on a test machine's loopback).
"""

from __future__ import annotations

import socket

from companion.control.procs import free_port

__all__ = ["free_port", "free_tcp_port", "free_udp_port"]


def free_udp_port() -> int:
    """A UDP port free on 127.0.0.1 right now (MAVLink links)."""
    return free_port(socket.SOCK_DGRAM)


def free_tcp_port() -> int:
    """A TCP port free on 127.0.0.1 right now (Zenoh ``tcp/127.0.0.1:<port>`` endpoints)."""
    return free_port(socket.SOCK_STREAM)
