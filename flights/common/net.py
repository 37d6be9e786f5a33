"""Loopback networking helpers shared by the sim launcher and the tests."""

from __future__ import annotations

import socket

LOOPBACK = "127.0.0.1"


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port on 127.0.0.1 that is free right now (UDP by default; pass socket.SOCK_STREAM for TCP).

    The kernel picks it by binding port 0; another process could take it
    before the caller binds, which is acceptable on a test/companion machine.
    """
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]
