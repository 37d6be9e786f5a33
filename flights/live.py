"""The live view's front door: a gate before foxglove-sdk's WebSocket server that checks who may come in.

``fly --live`` streams every record channel to Foxglove.  foxglove-sdk's server
(Rust) does the WebSocket protocol well, but it accepts a handshake from any
web page (any ``Origin``), any number of clients, and logs every refused
handshake as an error line.  So the SDK's server listens on a private loopback
port, and :class:`LiveGate` listens on the public one.  For each connection it
reads the HTTP upgrade request and admits it only if

* its ``Origin`` (sent by every browser) matches the allow-list — Foxglove's own
  web app and localhost by default, more with ``--live-origin`` — a request
  without one is a native client (Foxglove desktop, a script) and is admitted;
* it offers the SDK's subprotocol (``foxglove.sdk.v1``);
* fewer than ``max_clients`` are connected;

and then relays bytes both ways.  A refusal is an HTTP error answer and one
log line per kind of refusal (then only counted: :attr:`LiveGate.refused`).

Memory stays bounded however slowly a client reads: the SDK keeps at most
``LIVE_BACKLOG`` messages per client and drops the oldest (set where the
server is started, :func:`start_live`), and the relay thread of a client that
does not read simply waits on its socket, so nothing piles up here.
"""

from __future__ import annotations

import fnmatch
import logging
import socket
import threading
from collections import Counter
from dataclasses import dataclass

from flights.common.errors import UserError

SUBPROTOCOL = "foxglove.sdk.v1"
DEFAULT_ORIGINS = (
    "https://app.foxglove.dev",
    "https://*.foxglove.dev",
    "http://localhost",
    "http://localhost:*",
    "http://127.0.0.1",
    "http://127.0.0.1:*",
)
MAX_CLIENTS = 8  # a ground station, a laptop or two; each costs a relay thread and a backlog
LIVE_BACKLOG = 32  # messages per client in the SDK's queue; 50 non-reading clients once took 3.7 GB at its 1,024
# Images and depth maps at 5 Hz on the live view: at 30-40 frames/s of camera, truth and model depth a
# viewer on a radio link (or a busy ground laptop) falls behind, and the SDK then drops the oldest
# messages of every channel alike, 2 Hz telemetry and rare mission events first in effect.
# Depth is watched through its colourised previews (a few per second already, each sent); the depth maps
# themselves (log16z, which Foxglove cannot show) go once a second, for scripts that want metres.
DEFAULT_LIVE_RATES = (("/camera/image", 5.0), ("/camera/calibration", 1.0), ("/depth/*/stats", 0.0),
                      ("/depth/*/preview", 0.0), ("/truth/depth/preview", 0.0),
                      ("/depth/*", 1.0), ("/truth/depth", 1.0))  # fmt: skip
MAX_REQUEST_BYTES = 16 * 1024
REQUEST_TIMEOUT_S = 5.0

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LiveOptions:
    """Where and to whom ``fly --live`` streams (``--live-host``, ``--live-port``, ``--live-origin``, …)."""

    host: str = "127.0.0.1"
    port: int = 8765
    origins: tuple[str, ...] = ()  # added to DEFAULT_ORIGINS (fnmatch patterns)
    max_clients: int = MAX_CLIENTS
    # (topic pattern, most messages per second) for the live view only; the first match wins, later ones
    # (--live-rate) go first; 0 = every message.  The record keeps every message whatever these say.
    rates: tuple[tuple[str, float], ...] = DEFAULT_LIVE_RATES
    # camera images for a radio link: resized by image_scale (their calibration with them) and JPEG-encoded at
    # jpeg_quality (None: the record's quality) for the live view only (--live-scale, --live-jpeg-quality)
    image_scale: float = 1.0
    jpeg_quality: int | None = None

    def live_image_size(self, width: int, height: int) -> tuple[int, int]:
        """The live view's size of a ``width`` x ``height`` camera image."""
        s = min(1.0, self.image_scale)
        return max(1, round(width * s)), max(1, round(height * s))

    @property
    def reencodes_images(self) -> bool:
        return self.image_scale < 1.0 or self.jpeg_quality is not None

    def interval_s(self, topic: str) -> float:
        """Least wall time between two live messages on ``topic`` (0: no limit)."""
        for pattern, hz in self.rates:
            if fnmatch.fnmatchcase(topic, pattern):
                return 1.0 / hz if hz > 0 else 0.0
        return 0.0


def parse_request(head: bytes) -> dict[str, str]:
    """The headers of an HTTP request head (lower-case names); ``{}`` if it is not one."""
    lines = head.decode("latin-1").split("\r\n")
    if not lines or not lines[0].startswith("GET "):
        return {}
    headers = {}
    for line in lines[1:]:
        name, sep, value = line.partition(":")
        if sep:
            headers[name.strip().lower()] = value.strip()
    return headers


def origin_allowed(origin: str | None, patterns: tuple[str, ...]) -> bool:
    return origin is None or any(fnmatch.fnmatchcase(origin.lower(), p.lower()) for p in patterns)


class LiveGate:
    """Listens on ``host:port`` and relays admitted WebSocket clients to ``127.0.0.1:upstream_port``."""

    def __init__(
        self,
        upstream_port: int,
        host: str = "127.0.0.1",
        port: int = 8765,
        origins: tuple[str, ...] = DEFAULT_ORIGINS,
        max_clients: int = MAX_CLIENTS,
    ):
        self.upstream_port = upstream_port
        self.origins = tuple(origins)
        self.max_clients = max(1, int(max_clients))
        self.refused: Counter[str] = Counter()  # kind -> connections turned away
        self._lock = threading.Lock()
        self._active: set[socket.socket] = set()
        self._clients = 0
        self._closing = False
        try:
            self._listener = socket.create_server((host, port), reuse_port=False)
        except OSError as exc:
            raise UserError(f"--live: cannot listen on {host}:{port} ({exc.strerror or exc})") from None
        self.host, self.port = host, self._listener.getsockname()[1]
        self._listener.settimeout(0.2)
        self._thread = threading.Thread(target=self._accept_loop, name="live-gate", daemon=True)
        self._thread.start()

    @property
    def clients(self) -> int:
        with self._lock:
            return self._clients

    def _accept_loop(self) -> None:
        while not self._closing:
            try:
                conn, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            threading.Thread(target=self._serve, args=(conn,), name="live-client", daemon=True).start()

    def _refuse(self, conn: socket.socket, kind: str, status: str, why: str) -> None:
        with self._lock:
            self.refused[kind] += 1
            first = self.refused[kind] == 1
        if first:  # one line per kind; a page retrying every second must not fill the log
            log.warning("live view: refused a client: %s (further refusals of this kind are only counted)", why)
        body = why.encode()
        try:
            conn.sendall(f"HTTP/1.1 {status}\r\nContent-Type: text/plain\r\nContent-Length: {len(body)}\r\n"
                         f"Connection: close\r\n\r\n".encode() + body)  # fmt: skip
        except OSError:
            pass
        conn.close()

    def _read_head(self, conn: socket.socket) -> tuple[bytes, bytes] | None:
        conn.settimeout(REQUEST_TIMEOUT_S)
        buf = b""
        try:
            while b"\r\n\r\n" not in buf:
                chunk = conn.recv(4096)
                if not chunk or len(buf) + len(chunk) > MAX_REQUEST_BYTES:
                    return None
                buf += chunk
        except OSError:
            return None
        head, _, rest = buf.partition(b"\r\n\r\n")
        return head + b"\r\n\r\n", rest

    def _serve(self, conn: socket.socket) -> None:
        got = self._read_head(conn)
        if got is None:
            conn.close()
            return
        head, rest = got
        headers = parse_request(head)
        if headers.get("upgrade", "").lower() != "websocket":
            return self._refuse(conn, "not-websocket", "400 Bad Request", "not a WebSocket upgrade request")
        origin = headers.get("origin")
        if not origin_allowed(origin, self.origins):
            return self._refuse(conn, "origin", "403 Forbidden",
                                f"origin {origin!r} is not allowed (fly --live-origin PATTERN adds one)")  # fmt: skip
        offered = [p.strip() for p in headers.get("sec-websocket-protocol", "").split(",") if p.strip()]
        if SUBPROTOCOL not in offered:
            return self._refuse(conn, "subprotocol", "400 Bad Request",
                                f"the client offers {', '.join(offered) or 'no subprotocol'}, not {SUBPROTOCOL} "
                                f"(use a current Foxglove app)")  # fmt: skip
        with self._lock:
            full = self._closing or self._clients >= self.max_clients
            if not full:
                self._clients += 1
        if full:
            return self._refuse(conn, "full", "503 Service Unavailable",
                                f"{self.max_clients} clients are connected (fly --live-max-clients N)")  # fmt: skip
        try:
            self._relay(conn, head + rest)
        finally:
            with self._lock:
                self._clients -= 1

    def _relay(self, conn: socket.socket, first: bytes) -> None:
        try:
            up = socket.create_connection(("127.0.0.1", self.upstream_port), timeout=REQUEST_TIMEOUT_S)
            up.settimeout(None)
            up.sendall(first)
        except OSError:
            conn.close()
            return
        conn.settimeout(None)
        with self._lock:
            self._active.update((conn, up))

        def pump(src: socket.socket, dst: socket.socket) -> None:
            try:
                while chunk := src.recv(65536):
                    dst.sendall(chunk)  # blocks while a client does not read: the SDK's backlog drops instead
            except OSError:
                pass
            finally:
                for s in (src, dst):  # either side gone: end both directions
                    try:
                        s.shutdown(socket.SHUT_RDWR)
                    except OSError:
                        pass

        back = threading.Thread(target=pump, args=(up, conn), name="live-relay", daemon=True)
        back.start()
        pump(conn, up)
        back.join()
        with self._lock:
            self._active.difference_update((conn, up))
        conn.close()
        up.close()

    def close(self) -> None:
        """Stop listening and end every relayed connection (before the SDK server stops: it waits on them)."""
        self._closing = True
        self._listener.close()
        with self._lock:
            active = list(self._active)
        for s in active:
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        self._thread.join(2.0)
        total = sum(self.refused.values())
        if total > len(self.refused):
            log.warning("live view: %d connections refused in all (%s)", total,
                        ", ".join(f"{k}: {n}" for k, n in sorted(self.refused.items())))  # fmt: skip


class LiveServer:
    """foxglove-sdk's server on a private loopback port behind a :class:`LiveGate` on the public one."""

    def __init__(self, options: LiveOptions = LiveOptions()):
        import foxglove

        self.options = options
        # its own context: the writer logs the live view's (rate-limited) copy of each channel here
        self.context = context = foxglove.Context()

        if options.host not in ("127.0.0.1", "localhost", "::1"):
            log.warning("live view: listening on %s, reachable from the network (the default is 127.0.0.1)",
                        options.host)  # fmt: skip
        try:
            self._server = foxglove.start_server(name="uavdepth", host="127.0.0.1", port=0, context=context,
                                                 message_backlog_size=LIVE_BACKLOG)  # fmt: skip
        except Exception as exc:  # foxglove raises its own error types
            raise UserError(f"--live: cannot start the Foxglove server ({exc})") from None
        try:
            self.gate = LiveGate(self._server.port, options.host, options.port, DEFAULT_ORIGINS + options.origins,
                                 options.max_clients)  # fmt: skip
        except UserError:
            self._server.stop()
            raise

    @property
    def port(self) -> int:
        return self.gate.port

    def stop(self) -> None:
        self.gate.close()
        self._server.stop()


__all__ = ["DEFAULT_ORIGINS", "LIVE_BACKLOG", "MAX_CLIENTS", "SUBPROTOCOL", "LiveGate", "LiveOptions", "LiveServer"]
