"""The sim side of the camera stream: :class:`CameraStreamServer`, and :func:`attach_camera`'s render loop.

``uavdepth sim --camera`` calls :func:`attach_camera`: it renders the sim
camera on its own thread at the camera rate, fed the vehicle's truth poses
from the simulator's step listener, and publishes every frame to the server.

Slow clients never stall the sim: each client has its own short queue and a
sender thread; when the queue is full the oldest frame is dropped and counted
(per client, and in the next frame's ``dropped``).  In lockstep they do: a
full queue makes ``publish`` wait (``block_when_full``), so a client that
reads only as fast as its depth network holds the render thread, and through
it sim time (``uavdepth fly --lockstep``: every frame gets depth).  At most ``max_clients``
(16) are served; one more is told "server full" in a BYE and hung up on.
The server binds 127.0.0.1 unless told otherwise.
"""

from __future__ import annotations

import collections
import logging
import socket
import threading
import time
from dataclasses import dataclass, field

from flights.common.errors import UserError
from flights.common.frames import CameraMount
from flights.common.types import Frame
from sim.camera_stream.protocol import BYE, DEFAULT_PORT, FRAME, HELLO, VERSION, encode_frame, encode_message

MAX_CLIENTS = 16  # a sim has one flight and a viewer or two; each client is a thread and a frame queue

log = logging.getLogger(__name__)


class _ClientLink:
    """One connected client: a bounded queue drained by its own sender thread."""

    def __init__(self, sock: socket.socket, addr, queue_frames: int, on_gone, block_when_full: bool = False):
        self.sock, self.addr = sock, addr
        self.queue: collections.deque = collections.deque()
        self.queue_frames = queue_frames
        self.block_when_full = block_when_full
        self.cond = threading.Condition()
        self.dropped = 0
        self.sent = 0
        self.alive = True
        self._on_gone = on_gone
        self.thread = threading.Thread(target=self._run, name=f"camera-stream-{addr[1]}", daemon=True)

    def offer(self, header: dict, payload: bytes, kind: int = FRAME) -> None:
        with self.cond:
            while self.block_when_full and kind == FRAME and len(self.queue) >= self.queue_frames and self.alive:
                self.cond.wait(0.5)  # lockstep: the client's pace is the sim's; a client that is gone is not waited on
            if kind == FRAME and len(self.queue) >= self.queue_frames:
                self.queue.popleft()  # drop the oldest: the client gets the freshest frames
                self.dropped += 1
            self.queue.append((kind, header, payload))
            self.cond.notify_all()  # wakes the sender; a frame offer waiting for room rechecks and waits on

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
                    self.cond.notify_all()  # room in the queue: a waiting offer goes on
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
            self.cond.notify_all()


class CameraStreamServer:
    """Serves frames to any number of loopback clients; ``publish(frame)`` blocks on one only with ``block_when_full``."""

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
        block_when_full: bool = False,
    ):
        if depth_codec not in ("raw", "zlib"):
            raise ValueError(f"depth codec {depth_codec!r}: use 'raw' or 'zlib'")
        self.host, self.port = host, int(port)
        self.hello = dict(hello or {})
        self.mount = mount
        self.depth_codec = depth_codec
        self.queue_frames = max(1, int(queue_frames))
        self.block_when_full = block_when_full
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
            link = _ClientLink(conn, addr, self.queue_frames, self._forget, self.block_when_full)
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
    ``args`` are the options of :func:`sim.cli.add_camera_arguments`.
    Returns None without ``--camera``.
    """
    from sim.cli import camera_from_args  # the options are parsed where they are defined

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
        host, args.camera_port, hello=hello, mount=camera.mount, depth_codec=codec, queue_frames=queue_frames,
        block_when_full=lockstep,
    ).start()  # fmt: skip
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
