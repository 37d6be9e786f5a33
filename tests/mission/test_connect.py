"""Connecting by URL: udpin, udpout, tcpout and serial (a pty), each with a heartbeat-sending vehicle stand-in.

The stand-in is real MAVLink 2 (pymavlink's encoder) over real loopback
sockets or a pseudo-terminal, sending HEARTBEAT from system 1 / component 1
as PX4 does; that is all MAVSDK needs to discover an autopilot.
"""

from __future__ import annotations

import asyncio
import os
import pty
import re
import socket
import threading
import time
import tty

import pytest

from flights.common.errors import UserError
from mission.autopilot import Autopilot
from mission.links import pymavlink_args
from tests.helpers import free_udp_port


class Beacon:
    """Sends a heartbeat every 0.2 s through ``write(bytes)`` on a thread; ``poll()`` runs before each one."""

    def __init__(self, write, poll=lambda: None):
        from pymavlink.dialects.v20 import common as mavlink2

        class Out:
            def write(self, b):
                try:
                    write(b)
                except OSError:
                    pass

        self.mav = mavlink2.MAVLink(Out(), srcSystem=1, srcComponent=1)
        self.poll = poll
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self.stop.is_set():
            self.poll()
            self.mav.heartbeat_send(2, 12, 0, 0, 3)  # quadrotor, PX4, standby
            self.stop.wait(0.2)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(2)


def _udp_socket():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.05)
    return s


async def _connects(url: str) -> bool:
    ap = await Autopilot.connect(url, timeout_s=10)
    try:
        return ap.system is not None
    finally:
        await ap.close()


def test_udpin_url():
    port = free_udp_port()  # MAVSDK binds it; we send to it
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with Beacon(lambda b: out.sendto(b, ("127.0.0.1", port))):
        assert asyncio.run(_connects(f"udpin://127.0.0.1:{port}"))
    out.close()


def test_udpout_url():
    vehicle = _udp_socket()  # MAVSDK sends to us; we answer to where it sends from
    peer = {}

    def poll():
        try:
            _, peer["addr"] = vehicle.recvfrom(4096)
        except (TimeoutError, OSError):
            pass

    with Beacon(lambda b: peer and vehicle.sendto(b, peer["addr"]), poll):
        assert asyncio.run(_connects(f"udpout://127.0.0.1:{vehicle.getsockname()[1]}"))
    vehicle.close()


def test_tcpout_url():
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    server.settimeout(0.05)
    conn = {}

    def poll():
        if "c" not in conn:
            try:
                conn["c"], _ = server.accept()
            except (TimeoutError, OSError):
                pass

    with Beacon(lambda b: conn and conn["c"].sendall(b), poll):
        assert asyncio.run(_connects(f"tcpout://127.0.0.1:{server.getsockname()[1]}"))
    if "c" in conn:
        conn["c"].close()
    server.close()


def test_serial_url_on_a_pty():
    master, slave = pty.openpty()
    tty.setraw(master)
    name = os.ttyname(slave)
    try:
        with Beacon(lambda b: os.write(master, b)):
            assert asyncio.run(_connects(f"serial://{name}:57600"))
    finally:
        os.close(master)
        os.close(slave)


def test_a_silent_serial_port_is_said_to_be_silent_within_its_timeout():
    master, slave = pty.openpty()
    name = os.ttyname(slave)
    try:
        t0 = time.monotonic()
        with pytest.raises(UserError) as err:
            asyncio.run(Autopilot.connect(f"serial://{name}:57600", timeout_s=1))
        assert time.monotonic() - t0 < 5
        assert str(err.value).startswith(f"serial://{name}:57600: nothing arrived on {name} in 1 s — a silent port")
    finally:
        os.close(master)
        os.close(slave)


def test_bytes_that_never_parse_as_mavlink_are_said_to_be_a_wrong_baud_rate():
    master, slave = pty.openpty()
    tty.setraw(master)
    name = os.ttyname(slave)
    noise = bytes(range(256)) * 4  # a UART at the wrong rate: a steady stream of framing garbage
    try:
        with Beacon(lambda b: os.write(master, bytes(x ^ 0xA5 for x in b) + noise)):
            with pytest.raises(UserError, match=rf"serial://{name}:115200: \d+ bytes arrived on {name} in 2 s at "
                               r"115200 baud, none of them MAVLink — a wrong baud rate\?"):  # fmt: skip
                asyncio.run(Autopilot.connect(f"serial://{name}:115200", timeout_s=2))
    finally:
        os.close(master)
        os.close(slave)


def test_a_serial_port_that_is_not_there_is_said_at_once(tmp_path):
    t0 = time.monotonic()
    with pytest.raises(UserError, match=r"no serial port /dev/ttyNOPE0 — is the flight controller plugged in"):
        asyncio.run(Autopilot.connect("serial:///dev/ttyNOPE0:921600", timeout_s=10))
    assert time.monotonic() - t0 < 5  # at once: no 10 s timeout waited out


@pytest.mark.parametrize(
    "url, words",
    [
        ("udp-in://x", "not a MAVLink connection URL — use udpin://127.0.0.1:14540"),
        ("udpin://127.0.0.1", "expected udpin://HOST:PORT with a port 1..65535"),
        ("tcpout://:5760", "no host — e.g. tcpout://127.0.0.1:5760"),
        ("serial:///dev/ttyACM0:fast", "the baud rate after the last ':' must be a number"),
        ("serial://", "no serial device"),
    ],
)
def test_malformed_urls_name_what_is_wrong_and_the_forms_that_work(url, words):
    with pytest.raises(UserError, match=re.escape(f"{url}: {words}")):
        asyncio.run(Autopilot.connect(url, timeout_s=1))


def test_pymavlink_gets_the_same_links_in_its_own_spelling():
    assert pymavlink_args("udpin://127.0.0.1:14540") == ("udpin:127.0.0.1:14540", {})
    assert pymavlink_args("udpout://10.0.0.2:14550") == ("udpout:10.0.0.2:14550", {})
    assert pymavlink_args("tcpout://127.0.0.1:5760") == ("tcp:127.0.0.1:5760", {})
    assert pymavlink_args("tcpin://0.0.0.0:5760") == ("tcpin:0.0.0.0:5760", {})
    assert pymavlink_args("serial:///dev/ttyACM0:921600") == ("/dev/ttyACM0", {"baud": 921600})
    assert pymavlink_args("serial:///dev/ttyUSB0") == ("/dev/ttyUSB0", {"baud": 57600})
