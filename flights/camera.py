"""The companion computer's camera: one interface over OpenCV sources and the simulator's stream.

:func:`open_camera` takes what a user writes in ``camera.source`` / ``--camera``:

* ``sim`` or ``tcp://HOST:PORT`` — the simulator's camera stream
  (:class:`sim.camera_stream.CameraStreamClient`); frames carry truth depth
  and pose and are stamped on the sim clock;
* an integer (``0``) or ``/dev/videoN`` — a V4L2/USB device, asked for the spec's size, rate and
  ``camera.fourcc`` (``MJPG`` lets most USB cameras reach 30 fps at 720p); what the driver gives
  instead is logged and used;
* a video file path — read at its own frame rate (``realtime=True``, as a
  live camera would deliver it) or as fast as it decodes (``realtime=False``,
  for import);
* ``rtsp://`` / ``http(s)://`` URLs and GStreamer pipelines (anything with
  ``!``, e.g. a Jetson CSI camera: ``nvarguscamerasrc ! video/x-raw(memory:NVMM),width=1280,height=720 !
  nvvidconv ! video/x-raw,format=BGRx ! videoconvert ! video/x-raw,format=BGR ! appsink drop=1``) — handed
  to OpenCV as they are; an OpenCV built without GStreamer (pip's wheels are) is said to be one.

OpenCV cameras are read on their own thread into a one-frame slot, so a slow
consumer always gets the newest frame (a USB driver's buffer would otherwise
hand out ever older frames); frames the consumer never took are counted in
``overwritten``.  Frames are RGB, stamped with the capture time the driver
gives (V4L2 buffer timestamps, on the host's monotonic clock, through
``CAP_PROP_POS_MSEC``) where it is a plausible time of the last second, else
the host flight clock at ``read()`` return (``CAP_PROP_POS_MSEC`` as the
video position for files read off-line).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Protocol

import numpy as np

from flights.common.clock import monotonic_ns
from flights.common.errors import UserError
from flights.common.types import Frame, Intrinsics


class Camera(Protocol):
    """What the flight loop needs from a camera."""

    intrinsics: Intrinsics
    source: str

    def read(self, timeout_s: float = 1.0) -> Frame | None:
        """The next frame; None on timeout. Raises :class:`EndOfStream` when a file or stream has ended."""

    def close(self) -> None: ...


class EndOfStream(Exception):
    """The camera will deliver no more frames (end of file, stream closed)."""


def _is_url(source: str) -> bool:
    return "://" in source or "!" in source


class OpenCVCamera:
    """A device index, video file, RTSP/HTTP URL or GStreamer pipeline read with ``cv2.VideoCapture``."""

    def __init__(
        self,
        source: int | str,
        intrinsics: Intrinsics | None = None,
        *,
        realtime: bool = True,
        hfov_deg: float = 90.0,
        clock=monotonic_ns,
        size: tuple[int, int] | None = None,
        fps: float | None = None,
        fourcc: str | None = None,
    ):
        import cv2

        self.source = str(source)
        self._clock = clock
        self.requested: dict | None = None  # what a device gave when asked for size / fps / fourcc
        is_file = isinstance(source, str) and not _is_url(source) and not source.isdigit()
        is_file = is_file and not source.startswith("/dev/video")  # a V4L2 device by path
        if is_file and not Path(source).is_file():
            raise UserError(f"camera {source}: no such video file (give a device index, a file or an rtsp:// URL)")
        self.is_file = is_file
        if isinstance(source, str) and source.isdigit():
            source = int(source)
        gstreamer = isinstance(source, str) and "!" in source
        if gstreamer and not opencv_has_gstreamer():
            raise UserError(
                f"camera {self.source!r}: this OpenCV was built without GStreamer (pip's opencv-python wheels are), "
                "so a pipeline cannot open — use an OpenCV with GStreamer (JetPack's python3-opencv on a Jetson, "
                "or a source build), or give a device index, file or rtsp:// URL"
            )
        self.is_device = not is_file and not gstreamer and not (isinstance(source, str) and "://" in source)
        backend = cv2.CAP_GSTREAMER if gstreamer else cv2.CAP_ANY
        self._cap = cv2.VideoCapture(source, backend)
        if self._cap.isOpened() and self.is_device:
            self.requested = request_mode(self._cap, size, fps, fourcc)
        if not self._cap.isOpened():
            hint = "check the device is plugged in and not used by another program" if isinstance(source, int) else (
                "check the URL and that the stream is up" if not is_file else "OpenCV cannot decode this file")  # fmt: skip
            raise UserError(f"camera {self.source}: cannot open it ({hint})")
        w = int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        h = int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        if intrinsics is not None and (intrinsics.width, intrinsics.height) != (w, h) and w and h:
            intrinsics = intrinsics.scaled(w, h)  # same lens, the source's actual resolution
        if intrinsics is None:
            intrinsics = Intrinsics.from_hfov(w, h, np.radians(hfov_deg))
        self.intrinsics = intrinsics
        fps = self._cap.get(cv2.CAP_PROP_FPS)
        self.fps = fps if fps and fps > 0 else 30.0
        self.frame_count = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT)) if is_file else None
        self.realtime = realtime or not is_file
        self.overwritten = 0
        self._seq = 0
        self._slot: Frame | None = None
        self._ended = False
        self._error: str | None = None
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._thread = None
        if self.realtime:
            self._thread = threading.Thread(target=self._pump, name=f"camera-{self.source}", daemon=True)
            self._thread.start()

    def _grab(self) -> Frame | None:
        import cv2

        ok, bgr = self._cap.read()
        if not ok or bgr is None:
            return None
        if self.is_file and not self.realtime:
            t = int(round(self._cap.get(cv2.CAP_PROP_POS_MSEC) * 1e6))
        else:
            now = self._clock()
            t = driver_timestamp_ns(self._cap.get(cv2.CAP_PROP_POS_MSEC), now) if self.is_device else now
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        frame = Frame(t, rgb, self.intrinsics, seq=self._seq, meta={"source": self.source})
        self._seq += 1
        return frame

    def _pump(self) -> None:
        period = 1.0 / self.fps
        next_t = time.monotonic()
        while not self._stop.is_set():
            if self.is_file:  # a file delivers at its own rate, like the camera that made it
                delay = next_t - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                next_t += period
            frame = self._grab()
            with self._cond:
                if frame is None:
                    self._ended = True
                    self._cond.notify_all()
                    return
                if self._slot is not None:
                    self.overwritten += 1
                self._slot = frame
                self._cond.notify_all()

    def read(self, timeout_s: float = 1.0) -> Frame | None:
        if not self.realtime:
            frame = self._grab()
            if frame is None:
                raise EndOfStream(self.source)
            return frame
        with self._cond:
            self._cond.wait_for(lambda: self._slot is not None or self._ended, timeout=timeout_s)
            frame, self._slot = self._slot, None
            if frame is None and self._ended:
                raise EndOfStream(self.source)
            return frame

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self._cap.release()


def opencv_has_gstreamer() -> bool:
    """Whether this cv2 can open GStreamer pipelines (its build information says GStreamer: YES)."""
    import cv2

    for line in cv2.getBuildInformation().splitlines():
        if line.strip().startswith("GStreamer:"):
            return "YES" in line
    return False


def request_mode(cap, size: tuple[int, int] | None, fps: float | None, fourcc: str | None) -> dict:
    """Ask a V4L2 device for a pixel format, size and rate; what it gives instead is logged, and returned."""
    import logging

    import cv2

    if fourcc:
        cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*fourcc[:4].ljust(4)))
    if size:
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, size[0])
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, size[1])
    if fps:
        cap.set(cv2.CAP_PROP_FPS, fps)
    code = int(cap.get(cv2.CAP_PROP_FOURCC))
    got = {
        "size": (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))),
        "fps": cap.get(cv2.CAP_PROP_FPS),
        "fourcc": "".join(chr((code >> (8 * i)) & 0xFF) for i in range(4)).strip("\x00 ") if code else None,
    }
    asked = {"size": tuple(size) if size else None, "fps": fps, "fourcc": fourcc}
    for key, want in asked.items():
        if want and got[key] and (got[key] != want if key != "fps" else abs(got[key] - want) > 0.5):
            logging.getLogger("camera").warning("the camera gives %s %s, not the %s asked for", key, got[key], want)
    return got


def driver_timestamp_ns(pos_msec: float, now_ns: int) -> int:
    """A V4L2 frame's capture time: the driver's buffer timestamp (CLOCK_MONOTONIC, as OpenCV's
    CAP_PROP_POS_MSEC reports it) when it is a time of the last second before ``now_ns``, else ``now_ns``
    (a driver or backend that reports something else: 0, a frame count, another clock)."""
    t = int(round(pos_msec * 1e6)) if pos_msec and pos_msec > 0 else 0
    return t if 0 <= now_ns - t < 1_000_000_000 else now_ns


class SimStreamCamera:
    """The simulator's camera stream (frames with truth depth and pose, on the sim clock)."""

    def __init__(self, url: str, timeout_s: float = 10.0, lockstep: bool = False):
        from sim.camera_stream import CameraStreamClient

        self.source = url
        # CameraStreamClient's own errors are UserErrors naming the URL and what to do.  In lockstep it reads
        # only as fast as it is read, which holds the sim back: no frame is lost on the way.
        self._client = CameraStreamClient(url, connect_timeout=timeout_s, block_when_full=lockstep)
        self.intrinsics: Intrinsics | None = self._client.intrinsics
        self.mount = self._client.mount  # the sim's own mount: the truth of where its camera sits

    def read(self, timeout_s: float = 1.0) -> Frame | None:
        from sim.camera_stream import CameraStreamError

        try:
            frame = self._client.read(timeout_s)
        except CameraStreamError as exc:  # BYE, or the sim went away
            raise EndOfStream(str(exc)) from None
        if frame is not None and self.intrinsics is None:
            self.intrinsics = frame.intrinsics
        return frame

    def close(self) -> None:
        self._client.close()


def open_camera(
    source: int | str,
    intrinsics: Intrinsics | None = None,
    *,
    sim_url: str | None = None,
    realtime: bool = True,
    size: tuple[int, int] | None = None,
    fps: float | None = None,
    fourcc: str | None = None,
    lockstep: bool = False,
) -> Camera:
    """The camera for a ``camera.source`` value (see the module docstring); ``lockstep`` is for the sim's stream."""
    s = str(source)
    if s == "sim":
        if sim_url is None:
            raise UserError("camera: source 'sim' needs the simulator (fly with --sim, or give tcp://HOST:PORT)")
        return SimStreamCamera(sim_url, lockstep=lockstep)
    if s.startswith("tcp://"):
        return SimStreamCamera(s, lockstep=lockstep)
    return OpenCVCamera(source, intrinsics, realtime=realtime, size=size, fps=fps, fourcc=fourcc)
