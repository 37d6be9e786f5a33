"""The sim camera on the wire: a loopback TCP stream of frames with truth depth and pose, and its client.

``uavdepth sim --camera`` serves it (see :func:`attach_camera`); the
companion side reads it with :class:`CameraStreamClient` as ``Frame`` objects,
the same type a real OpenCV camera yields.

Wire format, version 1.  Every message is::

    magic b"UAVC" | u8 version | u8 kind | u32 header length | u64 payload length   (little-endian, 18 bytes)
    header: UTF-8 JSON | payload: bytes

Kinds: 1 HELLO (sent once on connect: camera intrinsics, mount, rate, world
seed), 2 FRAME, 3 BYE (the server is closing; the client ends iteration
cleanly).  A FRAME header holds ``seq``, ``t_capture_ns`` (sim clock),
``intrinsics``, ``mount``, ``position_ned``, ``q_ned_body`` (the vehicle's
truth pose at capture), ``dropped`` (frames this client missed so far) and
the payload layout: ``rgb`` (H x W x 3 uint8, raw) and ``depth`` (H x W
little-endian float32 metres, +inf sky, raw or zlib).  Raw depth is the
default: on loopback copying 0.5 MB costs far less than compressing it (zlib
level 1 makes a 480 x 270 city depth map 0.46 of its size but takes ~8 ms a
frame on the 2-core dev machine, measured); ``--camera-depth-codec zlib``
(``depth_codec="zlib"``) is for slower links.

Slow clients never stall the sim: each client has its own short queue and a
sender thread; when the queue is full the oldest frame is dropped and counted
(per client, and in the next frame's ``dropped``).  At most ``max_clients``
(16) are served; one more is told "server full" in a BYE and hung up on.
The server binds 127.0.0.1 unless told otherwise.
"""

from __future__ import annotations

import argparse
import collections
import json
import logging
import queue
import socket
import struct
import threading
import time
import zlib
from dataclasses import dataclass, field
from urllib.parse import urlparse

import numpy as np

from flights.common.errors import UserError
from flights.common.frames import CameraMount
from flights.common.types import Frame, Intrinsics

MAGIC = b"UAVC"
VERSION = 1
HELLO, FRAME, BYE = 1, 2, 3
_PREFIX = struct.Struct("<4sBBIQ")
DEFAULT_PORT = 5601
MAX_HEADER = 1 << 20
MAX_PAYLOAD = 1 << 30
MAX_CLIENTS = 16  # a sim has one flight and a viewer or two; each client is a thread and a frame queue

log = logging.getLogger(__name__)


class CameraStreamError(UserError):
    """The camera stream cannot be reached, broke, or sent something we cannot read."""


class CameraStreamClosed(CameraStreamError):
    """The server said goodbye: the simulation stopped streaming."""


# ---------------------------------------------------------------------------
# Encoding
# ---------------------------------------------------------------------------


def encode_message(kind: int, header: dict, payload: bytes = b"") -> bytes:
    h = json.dumps(header, separators=(",", ":")).encode()
    return _PREFIX.pack(MAGIC, VERSION, kind, len(h), len(payload)) + h + payload


def encode_frame(frame: Frame, mount: CameraMount | None = None, depth_codec: str = "raw") -> tuple[dict, bytes]:
    """A Frame as (header, payload) of a FRAME message; ``dropped`` is filled in per client."""
    rgb = np.ascontiguousarray(frame.image, dtype=np.uint8)
    payload = [rgb.tobytes()]
    header = {
        "seq": int(frame.seq),
        "t_capture_ns": int(frame.t_capture_ns),
        "intrinsics": frame.intrinsics.to_dict(),
        "rgb": {"shape": list(rgb.shape), "nbytes": rgb.nbytes, "codec": "raw"},
    }
    mount = mount or frame.meta.get("mount")
    if mount is not None:
        header["mount"] = mount.to_dict()
    if frame.truth_depth is not None:
        depth = np.ascontiguousarray(frame.truth_depth, dtype="<f4")
        raw = depth.tobytes()
        data = zlib.compress(raw, 1) if depth_codec == "zlib" else raw
        payload.append(data)
        header["depth"] = {"shape": list(depth.shape), "nbytes": len(data), "codec": depth_codec, "dtype": "<f4"}
    if frame.truth_pose is not None:
        p, q = frame.truth_pose
        header["position_ned"] = [float(x) for x in p]
        header["q_ned_body"] = [float(x) for x in q]
    return header, b"".join(payload)


def decode_frame(header: dict, payload: bytes, source: str = "") -> Frame:
    rgb_info = header["rgb"]
    n = int(rgb_info["nbytes"])
    image = np.frombuffer(payload[:n], np.uint8).reshape(rgb_info["shape"])
    depth = None
    if "depth" in header:
        d = header["depth"]
        data = payload[n : n + int(d["nbytes"])]
        if d["codec"] == "zlib":
            data = zlib.decompress(data)
        elif d["codec"] != "raw":
            raise CameraStreamError(f"camera stream {source}: unknown depth codec {d['codec']!r}")
        depth = np.frombuffer(data, np.dtype(d.get("dtype", "<f4"))).reshape(d["shape"]).astype(np.float32, copy=False)
    pose = None
    if "position_ned" in header:
        pose = (np.array(header["position_ned"], dtype=float), np.array(header["q_ned_body"], dtype=float))
    meta = {"source": source, "dropped": int(header.get("dropped", 0))}
    if "mount" in header:
        meta["mount"] = CameraMount.from_dict(header["mount"])
    return Frame(
        t_capture_ns=int(header["t_capture_ns"]),
        image=image,
        intrinsics=Intrinsics.from_dict(header["intrinsics"]),
        seq=int(header["seq"]),
        truth_depth=depth,
        truth_pose=pose,
        meta=meta,
    )


# ---------------------------------------------------------------------------
# Server
# ---------------------------------------------------------------------------


class _ClientLink:
    """One connected client: a bounded queue drained by its own sender thread."""

    def __init__(self, sock: socket.socket, addr, queue_frames: int, on_gone):
        self.sock, self.addr = sock, addr
        self.queue: collections.deque = collections.deque()
        self.queue_frames = queue_frames
        self.cond = threading.Condition()
        self.dropped = 0
        self.sent = 0
        self.alive = True
        self._on_gone = on_gone
        self.thread = threading.Thread(target=self._run, name=f"camera-stream-{addr[1]}", daemon=True)

    def offer(self, header: dict, payload: bytes, kind: int = FRAME) -> None:
        with self.cond:
            if kind == FRAME and len(self.queue) >= self.queue_frames:
                self.queue.popleft()  # drop the oldest: the client gets the freshest frames
                self.dropped += 1
            self.queue.append((kind, header, payload))
            self.cond.notify()

    def _run(self) -> None:
        try:
            while True:
                with self.cond:
                    while not self.queue and self.alive:
                        self.cond.wait()
                    if not self.queue:
                        break
                    kind, header, payload = self.queue.popleft()
                    dropped = self.dropped
                if kind == FRAME:
                    header = {**header, "dropped": dropped}
                self.sock.sendall(encode_message(kind, header, payload))
                if kind == FRAME:
                    self.sent += 1
                if kind == BYE:
                    break
        except OSError:
            pass  # the client went away; nothing to do but forget it
        finally:
            self.alive = False
            try:
                self.sock.close()
            except OSError:
                pass
            self._on_gone(self)

    def close(self) -> None:
        with self.cond:
            self.alive = False
            self.cond.notify()


class CameraStreamServer:
    """Serves frames to any number of loopback clients; ``publish(frame)`` never blocks on a client."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        *,
        hello: dict | None = None,
        mount: CameraMount | None = None,
        depth_codec: str = "raw",
        queue_frames: int = 2,
        max_clients: int = MAX_CLIENTS,
    ):
        if depth_codec not in ("raw", "zlib"):
            raise ValueError(f"depth codec {depth_codec!r}: use 'raw' or 'zlib'")
        self.host, self.port = host, int(port)
        self.hello = dict(hello or {})
        self.mount = mount
        self.depth_codec = depth_codec
        self.queue_frames = max(1, int(queue_frames))
        self.max_clients = max(1, int(max_clients))
        self.refused = 0  # connections turned away because max_clients were connected
        self._clients: list[_ClientLink] = []
        self._lock = threading.Lock()
        self._sock: socket.socket | None = None
        self._accept_thread: threading.Thread | None = None
        self._closing = False
        self.published = 0
        self.dropped_gone = 0  # drops counted on clients that have disconnected since

    def start(self) -> CameraStreamServer:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((self.host, self.port))
        except OSError as err:
            sock.close()
            raise UserError(
                f"camera stream: cannot listen on tcp://{self.host}:{self.port} ({err.strerror}); pick another --camera-port"
            ) from None
        sock.listen(8)
        sock.settimeout(0.2)
        self._sock = sock
        self.port = sock.getsockname()[1]
        self._accept_thread = threading.Thread(target=self._accept, name="camera-stream-accept", daemon=True)
        self._accept_thread.start()
        return self

    @property
    def url(self) -> str:
        return f"tcp://{self.host}:{self.port}"

    def _accept(self) -> None:
        while not self._closing:
            try:
                conn, addr = self._sock.accept()
            except TimeoutError:
                continue
            except OSError:
                break
            with self._lock:
                full = len(self._clients) >= self.max_clients
            if full:  # each client costs a thread and its queue: 1,000 idle ones once took 1.27 GB
                self._refuse(conn)
                continue
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn.settimeout(None)
            link = _ClientLink(conn, addr, self.queue_frames, self._forget)
            link.offer({"version": VERSION, **self.hello}, b"", kind=HELLO)
            with self._lock:
                self._clients.append(link)
            link.thread.start()

    def _refuse(self, conn: socket.socket) -> None:
        """Say BYE (why) and hang up, without a thread; logged once, then only counted."""
        self.refused += 1
        if self.refused == 1:
            log.warning("camera stream: %d clients connected, refusing more (max_clients); counting the rest",
                        self.max_clients)  # fmt: skip
        try:
            conn.settimeout(0.5)
            conn.sendall(encode_message(BYE, {"reason": f"server full: {self.max_clients} clients connected"}))
        except OSError:
            pass
        finally:
            conn.close()

    def _forget(self, link: _ClientLink) -> None:
        with self._lock:
            if link in self._clients:
                self._clients.remove(link)
                self.dropped_gone += link.dropped

    @property
    def clients(self) -> int:
        with self._lock:
            return len(self._clients)

    def stats(self) -> dict:
        with self._lock:
            live = list(self._clients)
        return {
            "clients": len(live),
            "published": self.published,
            "dropped": self.dropped_gone + sum(c.dropped for c in live),
            "sent": sum(c.sent for c in live),
        }

    def publish(self, frame: Frame) -> None:
        """Queue ``frame`` for every client (encoded once; nothing is encoded without clients)."""
        self.published += 1
        with self._lock:
            live = list(self._clients)
        if not live:
            return
        header, payload = encode_frame(frame, self.mount, self.depth_codec)
        for link in live:
            link.offer(header, payload)

    def close(self) -> None:
        """Say BYE to every client, stop accepting and sending."""
        self._closing = True
        with self._lock:
            live = list(self._clients)
        for link in live:
            link.offer({"reason": "the simulation stopped"}, b"", kind=BYE)
        deadline = time.monotonic() + 1.0
        for link in live:
            link.close()
            link.thread.join(max(0.0, deadline - time.monotonic()))
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        if self._accept_thread is not None:
            self._accept_thread.join(1.0)

    def __enter__(self) -> CameraStreamServer:
        return self.start() if self._sock is None else self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------------------
# Client
# ---------------------------------------------------------------------------


def parse_stream_url(url: str) -> tuple[str, int]:
    u = urlparse(url)
    if u.scheme != "tcp" or not u.hostname:
        raise CameraStreamError(
            f"camera stream URL {url!r}: expected tcp://HOST:PORT, e.g. tcp://127.0.0.1:{DEFAULT_PORT}"
        )
    try:
        port = u.port or DEFAULT_PORT
    except ValueError:
        raise CameraStreamError(f"camera stream URL {url!r}: the port is not a number 0..65535") from None
    return u.hostname, port


class CameraStreamClient:
    """Reads the stream of ``uavdepth sim --camera``: ``read(timeout)`` -> Frame | None, or iterate.

    A reader thread parses messages into a small buffer (``buffer`` frames,
    oldest dropped first, counted in ``dropped_local``) so a slow consumer
    always gets recent frames.  When the server goes away ``read`` raises
    :class:`CameraStreamError`; after the server's BYE it raises
    :class:`CameraStreamClosed` and iteration simply ends.
    """

    def __init__(self, url: str = f"tcp://127.0.0.1:{DEFAULT_PORT}", *, connect_timeout: float = 5.0, buffer: int = 4):
        self.url = url
        host, port = parse_stream_url(url)
        try:
            self._sock = socket.create_connection((host, port), timeout=connect_timeout)
        except OSError as err:
            raise CameraStreamError(
                f"camera stream {url}: cannot connect ({err.strerror or err}); is `uavdepth sim --camera` running on that port?"
            ) from None
        self._sock.settimeout(None)
        self._frames: queue.Queue = queue.Queue()
        self._buffer = max(1, int(buffer))
        self._end: CameraStreamError | None = None
        self.dropped_local = 0
        self.hello: dict = {}
        self._hello_ready = threading.Event()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="camera-stream-client", daemon=True)
        self._thread.start()
        if not self._hello_ready.wait(connect_timeout):
            self.close()
            raise CameraStreamError(
                f"camera stream {url}: connected, but no HELLO within {connect_timeout:g} s; is it a uavdepth camera stream?"
            )
        if self._end is not None and not self.hello:
            err = self._end
            self.close()
            raise err

    @property
    def intrinsics(self) -> Intrinsics | None:
        return Intrinsics.from_dict(self.hello["intrinsics"]) if "intrinsics" in self.hello else None

    @property
    def mount(self) -> CameraMount | None:
        return CameraMount.from_dict(self.hello["mount"]) if "mount" in self.hello else None

    def _recv_exact(self, n: int) -> bytes:
        buf = bytearray(n)
        view = memoryview(buf)
        got = 0
        while got < n:
            k = self._sock.recv_into(view[got:], n - got)
            if k == 0:
                raise ConnectionError("the server closed the connection")
            got += k
        return bytes(buf)

    def _run(self) -> None:
        try:
            while True:
                magic, version, kind, hlen, plen = _PREFIX.unpack(self._recv_exact(_PREFIX.size))
                if magic != MAGIC:
                    raise CameraStreamError(
                        f"camera stream {self.url}: not a uavdepth camera stream (bad magic {magic!r})"
                    )
                if version != VERSION:
                    raise CameraStreamError(
                        f"camera stream {self.url}: protocol version {version}, this client speaks {VERSION}; update uavdepth on both sides"
                    )
                if hlen > MAX_HEADER or plen > MAX_PAYLOAD:
                    raise CameraStreamError(f"camera stream {self.url}: message too large ({hlen} + {plen} bytes)")
                header = json.loads(self._recv_exact(hlen)) if hlen else {}
                payload = self._recv_exact(plen) if plen else b""
                if kind == HELLO:
                    self.hello = header
                    self._hello_ready.set()
                elif kind == FRAME:
                    frame = decode_frame(header, payload, self.url)
                    while self._frames.qsize() >= self._buffer:
                        try:
                            self._frames.get_nowait()
                            self.dropped_local += 1
                        except queue.Empty:
                            break
                    self._frames.put(frame)
                elif kind == BYE:
                    self._end = CameraStreamClosed(
                        f"camera stream {self.url}: {header.get('reason', 'the server closed the stream')}"
                    )
                    break
        except CameraStreamError as err:
            self._end = err
        except (OSError, ConnectionError, ValueError, struct.error) as err:
            if self._closed:
                self._end = CameraStreamClosed(f"camera stream {self.url}: closed")
            else:
                self._end = CameraStreamError(
                    f"camera stream {self.url}: lost the server ({err}); did `uavdepth sim` stop?"
                )
        finally:
            self._hello_ready.set()
            self._frames.put(None)  # wakes a waiting read

    def read(self, timeout: float | None = None) -> Frame | None:
        """The next frame; None if none came within ``timeout`` s.  Raises when the stream has ended."""
        if self._end is not None and self._frames.empty():
            raise self._end
        try:
            frame = self._frames.get(timeout=timeout)
        except queue.Empty:
            return None
        if frame is None:
            self._frames.put(None)  # keep the wake-up for later reads
            raise self._end or CameraStreamError(f"camera stream {self.url}: ended")
        return frame

    def __iter__(self):
        while True:
            try:
                yield self.read()
            except CameraStreamClosed:
                return

    def close(self) -> None:
        self._closed = True
        try:
            self._sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self._sock.close()
        self._thread.join(2.0)

    def __enter__(self) -> CameraStreamClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------------------
# `uavdepth sim --camera`
# ---------------------------------------------------------------------------


def add_camera_arguments(parser: argparse.ArgumentParser) -> None:
    """The camera options of ``uavdepth sim``."""
    g = parser.add_argument_group("camera", "the simulated flight camera and its loopback stream")
    g.add_argument("--camera", action="store_true", help="render the camera and serve it on tcp://127.0.0.1:PORT")
    g.add_argument(
        "--camera-port", type=int, default=DEFAULT_PORT, metavar="PORT", help=f"stream port (default {DEFAULT_PORT})"
    )
    g.add_argument(
        "--camera-rate", type=float, default=10.0, metavar="HZ", help="frames per second of sim time (default 10)"
    )
    g.add_argument("--camera-size", default="480x270", metavar="WxH", help="image size (default 480x270)")
    g.add_argument(
        "--camera-hfov", type=float, default=90.0, metavar="DEG", help="horizontal field of view (default 90)"
    )
    g.add_argument(
        "--camera-pitch",
        type=float,
        default=-15.0,
        metavar="DEG",
        help="mount pitch, negative looks down (default -15)",
    )
    g.add_argument(
        "--camera-noise", type=float, default=0.0, metavar="DN", help="sensor read noise, 8-bit levels (default 0)"
    )
    g.add_argument(
        "--camera-depth-codec",
        choices=("raw", "zlib"),
        default="raw",
        help="how truth depth travels: raw float32 (default, best on loopback) or zlib (about half the bytes)",
    )
    g.add_argument("--world", type=int, default=0, metavar="SEED", help="which procedural city (default 0)")
    g.add_argument(
        "--world-mesh", default=None, metavar="FILE", help="fly in this mesh (OBJ/GLB, metres, around home) instead"
    )


def parse_size(text: str, option: str = "--camera-size") -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise UserError(f"{option} {text!r}: expected WIDTHxHEIGHT, e.g. 480x270") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise UserError(f"{option} {text!r}: width and height must be 16..8192 pixels")
    return w, h


def camera_from_args(args, home=None):
    """(World, SimCamera) from the parsed camera options; bad values raise UserError."""
    from flights.common.frames import CameraMount as Mount
    from sim.camera import SimCamera
    from sim.world import DEFAULT_HOME, build_city, load_mesh_world

    w, h = parse_size(args.camera_size)
    if not 1.0 <= args.camera_hfov <= 170.0:
        raise UserError(f"--camera-hfov {args.camera_hfov}: must be 1..170 degrees")
    if not -90.0 <= args.camera_pitch <= 90.0:
        raise UserError(f"--camera-pitch {args.camera_pitch}: must be -90..90 degrees")
    if not 0.0 < args.camera_rate <= 120.0:
        raise UserError(f"--camera-rate {args.camera_rate}: must be in (0, 120] Hz")
    if args.camera_noise < 0:
        raise UserError(f"--camera-noise {args.camera_noise}: must be >= 0")
    home = home or DEFAULT_HOME
    world = load_mesh_world(args.world_mesh, home) if args.world_mesh else build_city(args.world, home=home)
    intr = Intrinsics.from_hfov(w, h, np.deg2rad(args.camera_hfov))
    mount = Mount(pitch=np.deg2rad(args.camera_pitch))
    cam = SimCamera(world, intr, mount, args.camera_rate, noise=args.camera_noise or None, seed=args.world)
    return world, cam


@dataclass
class CameraAttachment:
    """What :func:`attach_camera` started: close it when the simulation ends."""

    camera: object
    server: CameraStreamServer
    worker: threading.Thread
    listener: object
    simulator: object
    rendered: int = 0
    skipped: int = 0  # poses the render thread was too busy for (never in lockstep)
    error: BaseException | None = None
    last_frame: Frame | None = None  # the newest frame, for in-process users
    frame_listeners: list = field(default_factory=list)  # fn(Frame), called on the render thread

    def add_frame_listener(self, fn) -> None:
        """Get every frame in-process too: ``fn(frame)`` runs on the render thread (keep it short)."""
        self.frame_listeners.append(fn)

    def close(self) -> None:
        remove = getattr(self.simulator, "remove_step_listener", None)
        if remove is not None:
            remove(self.listener)
        self.listener.stop()
        self.worker.join(5.0)
        self.server.close()

    def stats(self) -> dict:
        error = None if self.error is None else f"{type(self.error).__name__}: {self.error}"
        return {"rendered": self.rendered, "skipped": self.skipped, "error": error, **self.server.stats()}

    def __enter__(self) -> CameraAttachment:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _PoseHandoff:
    """The step listener: hands each due pose to the render thread.

    The render thread owns the GL context.  In lockstep the sim thread waits
    for the previous frame before handing over the next (every frame is
    rendered, the sim just runs slower); otherwise a pose that finds the
    renderer busy is skipped, so the sim keeps real time.
    """

    def __init__(self, lockstep: bool):
        self.lockstep = lockstep
        self.cond = threading.Condition()
        self.pending = None
        self.busy = False
        self.stopped = False
        self.skipped = 0

    def __call__(self, state) -> None:
        with self.cond:
            if self.lockstep:
                while (self.pending is not None or self.busy) and not self.stopped:
                    self.cond.wait(0.5)
            elif self.pending is not None or self.busy:
                self.skipped += 1
                return
            self.pending = state
            self.cond.notify_all()

    def take(self):
        with self.cond:
            while self.pending is None and not self.stopped:
                self.cond.wait()
            state, self.pending = self.pending, None
            self.busy = state is not None
            return state

    def done(self) -> None:
        with self.cond:
            self.busy = False
            self.cond.notify_all()

    def stop(self) -> None:
        with self.cond:
            self.stopped = True
            self.cond.notify_all()


def attach_camera(simulator, args, *, queue_frames: int = 2) -> CameraAttachment | None:
    """With ``--camera``: build the world, camera and stream server, and render at the camera rate.

    ``simulator`` needs ``add_step_listener(fn, rate_hz)`` (fn gets a state
    with ``t_ns``, ``position_ned``, ``q_ned_body`` and, optionally,
    ``velocity_ned`` / ``angular_velocity_body``); ``simulator.cfg.home`` and
    ``simulator.cfg.lockstep`` are used when present.  ``queue_frames`` is how
    far a stream client may fall behind before its oldest frames are dropped.
    Returns None without ``--camera``.
    """
    if not getattr(args, "camera", False):
        return None
    cfg = getattr(simulator, "cfg", None)
    home = getattr(cfg, "home", None)
    lockstep = bool(getattr(cfg, "lockstep", False))
    world, camera = camera_from_args(args, home)
    hello = {
        "intrinsics": camera.intrinsics.to_dict(),
        "mount": camera.mount.to_dict(),
        "rate_hz": camera.rate_hz,
        "world_seed": world.seed,
        "world_mesh": getattr(args, "world_mesh", None),
    }
    host = getattr(args, "bind", None) or "127.0.0.1"  # `uavdepth sim --bind`, loopback by default
    codec = getattr(args, "camera_depth_codec", "raw")
    server = CameraStreamServer(
        host, args.camera_port, hello=hello, mount=camera.mount, depth_codec=codec, queue_frames=queue_frames
    ).start()
    handoff = _PoseHandoff(lockstep)
    att = CameraAttachment(camera, server, None, handoff, simulator)  # type: ignore[arg-type]

    ready = threading.Event()

    def render_loop():
        try:
            camera.renderer()  # the GL context lives on this thread
        except BaseException as err:
            att.error = err  # set before `ready`, so attach_camera sees it
            ready.set()
            camera.close()
            return
        ready.set()
        try:
            while True:
                state = handoff.take()
                if state is None:
                    break
                try:
                    frame = camera.capture(
                        state.t_ns,
                        state.position_ned,
                        state.q_ned_body,
                        velocity_ned=getattr(state, "velocity_ned", None),
                        omega_body=getattr(state, "angular_velocity_body", None),
                    )
                    server.publish(frame)
                    att.last_frame = frame
                    for fn in list(att.frame_listeners):
                        fn(frame)
                    att.rendered += 1
                finally:
                    handoff.done()
                att.skipped = handoff.skipped
        except BaseException as err:  # keep the sim alive; report on close/stats
            att.error = err
            handoff.stop()
        finally:
            camera.close()

    att.worker = threading.Thread(target=render_loop, name="sim-camera-render", daemon=True)
    att.worker.start()
    ready.wait()
    if att.error is not None:  # e.g. no EGL here: say so now, not silently serve nothing
        server.close()
        att.worker.join(5.0)
        raise att.error
    simulator.add_step_listener(handoff, camera.rate_hz)
    return att
