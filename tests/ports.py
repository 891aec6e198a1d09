"""Loopback ports for tests that open listeners.

Ports come from below the kernel's ephemeral range. A port inside it can be handed out as
the source port of some outgoing connection; worse, a client that dials a port nobody
listens on yet can connect to itself (TCP simultaneous open), and then the listener that
starts a moment later finds its port taken. Ports below the range are never chosen by the
kernel, so neither can happen.
"""

from __future__ import annotations

import random
import socket
from pathlib import Path

_RANGE_FILE = Path("/proc/sys/net/ipv4/ip_local_port_range")
_LOWEST = 20000
_rng = random.Random()


def _ephemeral_start() -> int:
    try:
        return int(_RANGE_FILE.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def free_port() -> int:
    """A TCP port on 127.0.0.1 below the ephemeral range that nothing listens on now."""
    top = max(_ephemeral_start() - 1, _LOWEST + 1000)
    for _ in range(200):
        port = _rng.randint(_LOWEST, top)
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
            try:
                probe.bind(("127.0.0.1", port))
            except OSError:
                continue
        return port
    raise RuntimeError(f"no free loopback port in {_LOWEST}-{top}")


def endpoint(port: int | None = None) -> str:
    """``tcp/127.0.0.1:<port>`` (a fresh free port when none is given)."""
    return f"tcp/127.0.0.1:{free_port() if port is None else port}"
