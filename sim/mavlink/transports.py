"""The byte carriers under the sim's MAVLink links: UDP (PX4 SITL's), a serial line (a pseudo-terminal or a real
device, as a flight controller's TELEM port), and a TCP server (as ArduPilot SITL's port 5760).

Each transport only moves bytes: ``send(data)``, ``receive() -> list[bytes]``, ``filenos()`` for the sim
loop's ``select``; the MAVLink state of a link (parser, stream rates, mission transfer) lives in
:mod:`sim.mavlink.link`.  Nothing here blocks or raises into the sim loop: a full buffer or a peer that
is gone drops the data, as a UART or UDP does.

Serial lines carry what their baud rate allows and nothing arrives intact at another rate.  A
pseudo-terminal has no wire, so :class:`SerialTransport` plays the wire's part: it reads the rate the
other end set (the pty shares one ``termios`` between its ends) and, while it is not the link's rate,
drops what arrives and sends its bytes garbled, as a UART receiving at the wrong rate would see them.
Bytes beyond what the rate carries in the time since the last send are dropped too, so a telemetry
stream too fat for 57600 baud loses messages here as it would on the cable.
"""

from __future__ import annotations

import os
import socket
import termios
import time
import tty

BAUD_RATES = {
    b: getattr(termios, f"B{b}")
    for b in (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600, 1000000, 1500000, 2000000)
    if hasattr(termios, f"B{b}")
}


class UdpTransport:
    """PX4 SITL's UDP link: binds an ephemeral port on ``bind`` and sends to ``bind:port`` (its ``udpout``)."""

    def __init__(self, bind: str, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sock.bind((bind, 0))
        self.remote = (bind, port)

    @property
    def local_port(self) -> int:
        return self.sock.getsockname()[1]

    def describe(self) -> str:
        return f"udp {self.remote[0]}:{self.remote[1]}"

    def filenos(self) -> list[int]:
        return [self.sock.fileno()]

    def send(self, data: bytes) -> bool:
        try:
            self.sock.sendto(data, self.remote)
            return True
        except OSError:  # nobody listening (ECONNREFUSED from an earlier datagram), buffer full: drop, like UDP
            return False

    def receive(self) -> list[bytes]:
        chunks = []
        for _ in range(256):
            try:
                data, _addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP port unreachable reported on a later call
                continue
            chunks.append(data)
        return chunks

    def close(self) -> None:
        self.sock.close()


class SerialTransport:
    """A serial line at ``baud``: a new pseudo-terminal (``device="pty"``; its path is :attr:`path`) or a tty
    device (the far end of a ``socat`` pair, or a USB-serial adapter wired to a companion computer)."""

    def __init__(self, device: str, baud: int = 921600):
        if baud not in BAUD_RATES:
            raise ValueError(f"baud rate {baud}: choose one of {', '.join(map(str, BAUD_RATES))}")
        self.baud = baud
        self._speed = BAUD_RATES[baud]
        self._hold = None  # our own handle on a pty's far end: it stays usable as clients come and go
        if device == "pty":
            self.fd, self._hold = os.openpty()
            self.path = os.ttyname(self._hold)
            tty.setraw(self._hold)  # no echo, no line editing: a clean 8-bit line until a client sets its own
            self._set_speed(self._hold)
            self.is_pty = True
        else:
            self.fd = os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
            tty.setraw(self.fd)
            self._set_speed(self.fd)
            self.path = device
            self.is_pty = False
        os.set_blocking(self.fd, False)
        self._budget = 0.0  # bytes the line may still carry now (refilled at baud / 10 bytes per second)
        self._budget_t = time.monotonic()
        self._checked_t = 0.0
        self._rate_ok = True
        self.dropped_bytes = 0  # lost: over the line's rate, a full buffer, or received at another rate
        self.garbled_bytes = 0  # sent while the far end reads at another rate (arrive, but never parse)

    def _set_speed(self, fd: int) -> None:
        attrs = termios.tcgetattr(fd)
        attrs[4] = attrs[5] = self._speed
        termios.tcsetattr(fd, termios.TCSANOW, attrs)

    def describe(self) -> str:
        return f"serial {self.path} at {self.baud} baud"

    def filenos(self) -> list[int]:
        return [self.fd]

    def rate_matches(self) -> bool:
        """Whether the other end reads at our rate (a real device: always assumed; a pty: its termios says)."""
        if not self.is_pty:
            return True
        now = time.monotonic()
        if now - self._checked_t > 0.2:
            self._checked_t = now
            try:
                attrs = termios.tcgetattr(self.fd)
                self._rate_ok = attrs[4] == self._speed and attrs[5] == self._speed
            except termios.error:
                self._rate_ok = True
        return self._rate_ok

    def send(self, data: bytes) -> bool:
        now = time.monotonic()
        self._budget = min(self._budget + (now - self._budget_t) * self.baud / 10, self.baud / 10 * 0.1)
        self._budget_t = now
        if len(data) > self._budget:  # more than the line carries: lost, as from a full UART buffer
            self.dropped_bytes += len(data)
            return False
        self._budget -= len(data)
        garbled = not self.rate_matches()
        if garbled:
            data = bytes(b ^ 0xA5 for b in data)  # what a receiver at the wrong rate makes of our bytes
        try:
            os.write(self.fd, data)
            self.garbled_bytes += len(data) if garbled else 0
            return True
        except OSError:  # EAGAIN (nobody reading, buffer full) or EIO (no one on the far end): dropped
            self.dropped_bytes += len(data)
            return False

    def receive(self) -> list[bytes]:
        chunks = []
        for _ in range(64):
            try:
                data = os.read(self.fd, 4096)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # EIO: the far end closed; it may open again
                break
            if not data:
                break
            chunks.append(data)
        if chunks and not self.rate_matches():
            self.dropped_bytes += sum(map(len, chunks))
            return []  # sent at another rate: framing errors, no bytes worth parsing
        return chunks

    def close(self) -> None:
        for fd in (self.fd, self._hold):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass


class TcpServerTransport:
    """A TCP server on ``bind:port`` for one client at a time (ArduPilot SITL's 5760; ``tcpout://`` in MAVSDK).

    A second client is accepted and closed at once: two ground stations on one stream would both think they own it.
    """

    def __init__(self, bind: str, port: int):
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind((bind, port))
        self.server.listen(1)
        self.server.setblocking(False)
        self.client: socket.socket | None = None
        self.refused = 0

    @property
    def local_port(self) -> int:
        return self.server.getsockname()[1]

    def describe(self) -> str:
        host, port = self.server.getsockname()[:2]
        return f"tcp {host}:{port}"

    def filenos(self) -> list[int]:
        return [self.server.fileno()] + ([self.client.fileno()] if self.client is not None else [])

    def _accept(self) -> None:
        while True:
            try:
                conn, _addr = self.server.accept()
            except (BlockingIOError, InterruptedError, OSError):
                return
            if self.client is None:
                conn.setblocking(False)
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self.client = conn
            else:
                self.refused += 1
                conn.close()

    def _drop_client(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None

    def send(self, data: bytes) -> bool:
        if self.client is None:
            return False
        try:
            sent = self.client.send(data)
            return sent == len(data)  # a partial send leaves a torn message; the parser on the far end resyncs
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:
            self._drop_client()
            return False

    def receive(self) -> list[bytes]:
        self._accept()
        if self.client is None:
            return []
        chunks = []
        for _ in range(64):
            try:
                data = self.client.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self._drop_client()
                break
            if not data:  # the client hung up: the next one may connect
                self._drop_client()
                break
            chunks.append(data)
        return chunks

    def close(self) -> None:
        self._drop_client()
        self.server.close()
