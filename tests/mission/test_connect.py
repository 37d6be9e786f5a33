"""Connecting by URL: udpin, udpout, tcpout and serial (a pty), each with a heartbeat-sending vehicle stand-in.

The stand-in is real MAVLink 2 (pymavlink's encoder) over real loopback
sockets or a pseudo-terminal, sending HEARTBEAT from system 1 / component 1
as PX4 does; that is all MAVSDK needs to discover an autopilot.
"""

from __future__ import annotations

import asyncio
import os
import pty
import socket
import threading
import tty

import pytest

from flights.common.errors import UserError
from mission.autopilot import Autopilot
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


def test_silent_serial_port_times_out_with_the_usual_message():
    master, slave = pty.openpty()
    name = os.ttyname(slave)
    try:
        with pytest.raises(UserError, match=rf"no heartbeat on serial://{name}:57600 after 1 s — is the vehicle"):
            asyncio.run(Autopilot.connect(f"serial://{name}:57600", timeout_s=1))
    finally:
        os.close(master)
        os.close(slave)


def test_malformed_url_names_the_forms_that_work():
    with pytest.raises(UserError, match=r"cannot open udp-in://x .* use udpin://HOST:PORT"):
        asyncio.run(Autopilot.connect("udp-in://x", timeout_s=1))
