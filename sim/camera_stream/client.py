"""The companion side of the camera stream: :class:`CameraStreamClient` reads ``uavdepth sim --camera`` as Frames."""

from __future__ import annotations

import json
import queue
import socket
import struct
import threading
import time

from flights.common.frames import CameraMount
from flights.common.types import Frame, Intrinsics
from sim.camera_stream.protocol import (
    BYE,
    DEFAULT_PORT,
    FRAME,
    HELLO,
    PREFIX,
    CameraStreamClosed,
    CameraStreamError,
    decode_frame,
    decode_prefix,
    parse_stream_url,
)


class CameraStreamClient:
    """Reads the stream of ``uavdepth sim --camera``: ``read(timeout)`` -> Frame | None, or iterate.

    A reader thread parses messages into a small buffer (``buffer`` frames,
    oldest dropped first, counted in ``dropped_local``) so a slow consumer
    always gets recent frames; with ``block_when_full`` it stops reading
    instead, and the socket holds the server back (lockstep: every frame).  When the server goes away ``read`` raises
    :class:`CameraStreamError`; after the server's BYE it raises
    :class:`CameraStreamClosed` and iteration simply ends.
    """

    def __init__(
        self,
        url: str = f"tcp://127.0.0.1:{DEFAULT_PORT}",
        *,
        connect_timeout: float = 5.0,
        buffer: int = 4,
        block_when_full: bool = False,
    ):
        self.url = url
        host, port = parse_stream_url(url)
        try:
            self._sock = socket.create_connection((host, port), timeout=connect_timeout)
        except OSError as err:
            raise CameraStreamError(
                f"camera stream {url}: cannot connect ({err.strerror or err}); is `uavdepth sim --camera` running on that port?"
            ) from None
        self._sock.settimeout(None)
        self._buffer = max(1, int(buffer))
        self._block = block_when_full
        self._frames: queue.Queue = queue.Queue()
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
                kind, hlen, plen = decode_prefix(self._recv_exact(PREFIX.size), self.url)
                header = json.loads(self._recv_exact(hlen)) if hlen else {}
                payload = self._recv_exact(plen) if plen else b""
                if kind == HELLO:
                    self.hello = header
                    self._hello_ready.set()
                elif kind == FRAME:
                    frame = decode_frame(header, payload, self.url)
                    while self._block and self._frames.qsize() >= self._buffer and not self._closed:
                        time.sleep(0.005)  # lockstep: leave the rest in the socket until the consumer takes one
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
