"""Small helpers the test modules share: free loopback ports, bounded waits, a record with a torn image."""

from __future__ import annotations

import os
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


def tear_image(src, dst, index: int = 2):
    """``src`` rewritten uncompressed with the ``index``-th camera JPEG's headers zeroed: undecodable, as a torn
    write or a bad sector leaves it; every other message intact."""
    from flights.record import RecordReader, RecordWriter

    reader = RecordReader(src)
    plain = str(dst) + ".plain"
    with RecordWriter(plain, block_when_full=True, compression="none") as w:
        for name, values in reader.metadata.items():
            w.write_metadata(name, values)
        for raw in reader.sorted_raw_messages():
            w.log_raw(raw)
    data = bytearray(open(plain, "rb").read())
    starts = [i for i in range(len(data) - 3) if data[i : i + 3] == b"\xff\xd8\xff"]
    s = starts[index]
    data[s + 2 : s + 300] = bytes(298)
    with open(dst, "wb") as f:
        f.write(bytes(data))
    os.unlink(plain)
    return dst
