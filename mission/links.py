"""MAVLink connection URLs, one spelling for MAVSDK and pymavlink, and a first look at a serial port.

The spelling is MAVSDK's, which PX4 and QGroundControl users already write::

    udpin://127.0.0.1:14540     listen for the autopilot's datagrams (PX4 SITL, a Wi-Fi or Ethernet link)
    udpout://192.168.1.10:14550 send to an autopilot that listens
    tcpout://127.0.0.1:5760     connect to an autopilot's TCP server (ArduPilot SITL, a network radio)
    tcpin://0.0.0.0:5760        wait for the autopilot to connect
    serial:///dev/ttyACM0:921600 a flight controller on USB, or a telemetry radio (baud after the last ':')

:func:`parse_url` checks one and says what is wrong with it; :func:`pymavlink_args` gives the same link
to ``pymavlink.mavutil.mavlink_connection``.  Before MAVSDK opens a serial port, :func:`probe_serial`
reads it for a moment, because MAVSDK says only "no heartbeat" whether the port is silent, at the wrong
baud rate, or not there: here each is its own message (a wrong rate shows as bytes that never parse
as MAVLink).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

from flights.common.errors import UserError

SCHEMES = ("udpin", "udpout", "tcpin", "tcpout", "serial")
DEFAULT_BAUD = 57600  # MAVSDK's and pymavlink's default (a SiK telemetry radio)
_EXAMPLES = (
    "udpin://127.0.0.1:14540, udpout://HOST:PORT, tcpout://HOST:5760, tcpin://0.0.0.0:5760 "
    "or serial:///dev/ttyACM0:921600"
)


@dataclass(frozen=True)
class LinkUrl:
    """A parsed connection URL: ``scheme`` plus host and port, or a serial ``path`` and ``baud``."""

    url: str
    scheme: str
    host: str = ""
    port: int = 0
    path: str = ""
    baud: int = DEFAULT_BAUD

    @property
    def is_serial(self) -> bool:
        return self.scheme == "serial"


def parse_url(url: str) -> LinkUrl:
    """Check ``url`` and split it; a wrong one is a UserError naming the part that is wrong."""
    scheme, sep, rest = url.partition("://")
    if not sep or scheme not in SCHEMES:
        raise UserError(f"{url}: not a MAVLink connection URL — use {_EXAMPLES}")
    if scheme == "serial":
        path, baud = rest, DEFAULT_BAUD
        head, colon, tail = rest.rpartition(":")
        if colon:
            if not tail.isdigit() or int(tail) <= 0:
                raise UserError(f"{url}: the baud rate after the last ':' must be a number, e.g. {head}:921600")
            path, baud = head, int(tail)
        if not path:
            raise UserError(f"{url}: no serial device — e.g. serial:///dev/ttyACM0:921600")
        return LinkUrl(url, scheme, path=path, baud=baud)
    host, colon, port = rest.rpartition(":")
    if not colon or not port.isdigit() or not 0 < int(port) <= 65535:
        raise UserError(f"{url}: expected {scheme}://HOST:PORT with a port 1..65535")
    if not host:
        raise UserError(f"{url}: no host — e.g. {scheme}://127.0.0.1:{port}")
    return LinkUrl(url, scheme, host=host, port=int(port))


def pymavlink_args(url: str) -> tuple[str, dict]:
    """``mavutil.mavlink_connection(*args)`` for ``url``: the same link in pymavlink's spelling."""
    link = parse_url(url)
    if link.is_serial:
        return link.path, {"baud": link.baud}
    device = {"udpin": "udpin", "udpout": "udpout", "tcpout": "tcp", "tcpin": "tcpin"}[link.scheme]
    return f"{device}:{link.host}:{link.port}", {}


def probe_serial(link: LinkUrl, timeout_s: float) -> None:
    """Read the serial port of ``link`` until a MAVLink HEARTBEAT arrives, or say plainly why none does.

    A port that is not there, or not ours to open, fails at once; otherwise within ``timeout_s``: nothing at
    all arrives (a silent port), or bytes arrive that never parse as MAVLink (the wrong baud rate).
    """
    import serial  # pyserial: pymavlink's serial links use it too

    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import common as mavlink

    if not os.path.exists(link.path):
        raise UserError(f"{link.url}: no serial port {link.path} — is the flight controller plugged in? "
                        "(ls /dev/serial/by-id/ lists the ones there are)")  # fmt: skip
    try:
        port = serial.Serial(link.path, link.baud, timeout=0.1)
    except serial.SerialException as exc:
        if isinstance(exc.__context__, PermissionError) or "Permission denied" in str(exc):
            raise UserError(f"{link.url}: no permission to open {link.path} — add your user to the 'dialout' "
                            "group (and log in again)") from None  # fmt: skip
        raise UserError(f"{link.url}: cannot open {link.path}: {exc}") from None
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    got = 0
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline:
            data = port.read(4096)
            got += len(data)
            for msg in (parser.parse_buffer(data) or []) if data else []:
                if msg is not None and msg.get_type() == "HEARTBEAT":
                    return
    except serial.SerialException as exc:
        raise UserError(f"{link.url}: reading {link.path} failed: {exc}") from None
    finally:
        port.close()
    if got:
        raise UserError(
            f"{link.url}: {got} bytes arrived on {link.path} in {timeout_s:g} s at {link.baud} baud, none of them "
            "MAVLink — a wrong baud rate? It must match the autopilot's port (PX4 SER_TELn_BAUD, ArduPilot SERIALn_BAUD)"
        )
    raise UserError(
        f"{link.url}: nothing arrived on {link.path} in {timeout_s:g} s — a silent port: is the autopilot powered, "
        "MAVLink enabled on that port (PX4 MAV_n_CONFIG, ArduPilot SERIALn_PROTOCOL 2), TX and RX crossed?"
    )
