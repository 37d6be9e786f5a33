"""Small helpers the test modules share: free loopback ports and bounded waits."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable

from flights.common.net import free_port


def free_udp_port() -> int:
    return free_port(socket.SOCK_DGRAM)


def free_tcp_port() -> int:
    return free_port(socket.SOCK_STREAM)


def wait_for(condition: Callable[[], object], timeout_s: float, what: str, poll_s: float = 0.05):
    """Poll ``condition`` until it returns something truthy; fail the test naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")
