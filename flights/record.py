"""The flight record: one MCAP file with Foxglove schemas — writer, reader, and recovery of unfinished files.

Channels (all stamped with the flight clock in ns as MCAP ``log_time``, and the
same time in each message's ``timestamp``; frame-bound channels carry the
frame's *capture* time, so everything about one frame shares one log time):

=========================  ==========================  ===========================================
topic                      schema                      what
=========================  ==========================  ===========================================
/camera/image              foxglove.CompressedImage    JPEG or PNG, frame_id ``camera``
/camera/calibration        foxglove.CameraCalibration  intrinsics (plumb_bob)
/tf                        foxglove.FrameTransform     map→world (ENU→NED), world→base_link, base_link→camera
/pose                      foxglove.PoseInFrame        vehicle pose interpolated to the frame time
/gps                       foxglove.LocationFix        WGS84 fix
/telemetry                 JSON                        battery, mode, armed, speeds
/depth/<model>             foxglove.CompressedImage    metric depth (m) as a log16 PNG, nan = unknown
/depth/<model>/stats       JSON                        latency, scale, drops
/truth/depth               foxglove.CompressedImage    sim only, log16 PNG; inf = sky
/truth/pose                foxglove.PoseInFrame        sim only
/mission/events            JSON                        item reached, mode changes, failsafes
=========================  ==========================  ===========================================

Frames: ``world`` is local NED at home, ``base_link`` body FRD, ``camera`` the
optical frame; ``map`` is the same place as ENU (z up), the parent of ``world``,
so Foxglove's 3D panel with display frame ``map`` shows the vehicle above its
ground grid (``docs/foxglove/uavdepth.json`` does so).  Metadata records: ``uavdepth`` (what made the file, clock),
``spec``, ``software``, ``camera``, ``model/<name>`` (model cards).

Writing (:class:`RecordWriter`) goes through foxglove-sdk's MCAP writer (Rust,
lz4 chunks by default) on one background thread fed by a bounded queue; ``log_*`` calls
only enqueue, so the flight loop never waits on disk or compression.  A full
queue drops the message and counts it (``RecordWriter.dropped``) rather than
block.  The writer thread closes the current chunk every ``flush_interval_s``
(0.5 s by default): foxglove streams a chunk's body with a placeholder length
and patches it on close, so an unclosed chunk is unreadable, and periodic
flushes bound what a SIGKILL can lose to that interval plus the queue.

Depth channels (``record.depth_codec``, :mod:`flights.record_codecs`): ``log16``
(the default) is a ``foxglove.CompressedImage`` with ``format`` ``png`` holding
a 16-bit single-channel PNG of a log code (0 = +inf, 1 = nan, k >= 2 =
0.01 m·exp(0.0019·(k-2))), relative error ≤ 0.095 %
(:data:`~flights.record_codecs.DEPTH_MAX_REL_ERROR`, 7.6 cm at 80 m) for every
depth from 0.01 m up; the channel's metadata ``depth_codec`` =
``{"name": "log16", "min_m": 0.01, "step": 0.0019}`` says so, and readers decode
with those values.  Foxglove shows such a channel as a grey image of the *code*
(brighter = farther), not of metres.  ``32FC1`` is the original format, a
``foxglove.RawImage`` 32FC1 rounded to 12 mantissa bits (relative error ≤
0.012 %, see :func:`round_mantissa`; ``depth_mantissa_bits=None`` keeps it
lossless); readers take both, so old records read, replay and compare as
before (a replay of one writes its new depth as log16, next to the old
channels carried over as they were).  Measured (``bench/record.py``, rendered
640x192 frames of JPEG + truth + RTS-Mono-XS depth): 137 against 364 KB per
frame, the truth map 6.6x and the model's 2.3x smaller (a network's depth has
texture above the code's 0.19 % step, which the code keeps); a demo-spec flight
(480x270): 125 against 464 KB per frame.  The price is the writer's CPU: PNG
deflate takes it from ~140 to ~70 frames/s of that frame.
Chunks are lz4 unless ``record.compression`` says ``zstd``: on the demo
flight's 32FC1 depth maps zstd packs 1.6x tighter (ratio 5.3 against 3.3) but
costs the writer thread ~1.7x the CPU (~190 against ~300 frames/s of image
+ two 480x270 depth maps), and on two cores that CPU is taken from inference:
replay ran 5-15 % slower with zstd in the same run.  Disk is the cheaper of
the two on a companion computer.

Reading (:class:`RecordReader`) streams the file record by record (mcap's
``StreamReader``) instead of trusting the summary, so an unfinished file — no
footer, a torn last chunk — reads up to its last complete chunk and says so
(``complete``, ``damage``).  :func:`recover` writes such a file out as a
finalized copy.
"""

from __future__ import annotations

import heapq
import json
import os
import queue
import shutil
import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flights import record_codecs
from flights.common import frames
from flights.common.errors import UserError
from flights.common.types import Intrinsics
from flights.live import LiveOptions, LiveServer

MCAP_MAGIC = b"\x89MCAP0\r\n"

TOPIC_IMAGE = "/camera/image"
TOPIC_CALIBRATION = "/camera/calibration"
TOPIC_TF = "/tf"
TOPIC_POSE = "/pose"
TOPIC_GPS = "/gps"
TOPIC_TELEMETRY = "/telemetry"
TOPIC_TRUTH_DEPTH = "/truth/depth"
TOPIC_TRUTH_POSE = "/truth/pose"
TOPIC_EVENTS = "/mission/events"
DEPTH_PREFIX = "/depth/"

FRAME_MAP = "map"  # local ENU at home, z up: the frame Foxglove's 3D panel should display (map -> world is static)
FRAME_WORLD = "world"  # local NED at home
FRAME_BODY = "base_link"  # body FRD
FRAME_CAMERA = "camera"  # optical: x right, y down, z forward


def depth_topic(model: str) -> str:
    return f"{DEPTH_PREFIX}{model}"


def stats_topic(model: str) -> str:
    return f"{DEPTH_PREFIX}{model}/stats"


def model_of_topic(topic: str) -> str | None:
    """``/depth/rtsmono-xs`` -> ``rtsmono-xs``; None for stats or other topics."""
    if topic.startswith(DEPTH_PREFIX) and not topic.endswith("/stats"):
        return topic[len(DEPTH_PREFIX) :]
    return None


_JSON_SCHEMAS: dict[str, dict] = {
    "telemetry": {
        "title": "uavdepth.Telemetry",
        "type": "object",
        "properties": {
            "battery_remaining": {"type": "number", "description": "0..1"},
            "battery_voltage_v": {"type": "number"},
            "flight_mode": {"type": "string"},
            "armed": {"type": "boolean"},
            "in_air": {"type": "boolean"},
            "ground_speed_m_s": {"type": "number"},
            "climb_rate_m_s": {"type": "number"},
            "velocity_ned_m_s": {"type": "array", "items": {"type": "number"}},
        },
    },
    "stats": {
        "title": "uavdepth.DepthStats",
        "type": "object",
        "properties": {
            "latency_ms": {"type": "object"},
            "scale": {"type": "number"},
            "relative": {"type": "boolean"},
            "frames_in": {"type": "integer", "description": "camera frames offered so far"},
            "frames_inferred": {"type": "integer"},
            "frames_dropped": {"type": "integer", "description": "stale frames skipped so far"},
            "age_ms": {"type": "number", "description": "capture to result"},
        },
    },
    "events": {
        "title": "uavdepth.MissionEvent",
        "type": "object",
        "properties": {"kind": {"type": "string"}, "text": {"type": "string"}},
    },
}


def _stamp(t_ns: int):
    from foxglove.messages import Timestamp

    t_ns = int(t_ns)
    return Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)


def _vec_quat(position, q_wxyz):
    from foxglove.messages import Quaternion, Vector3

    x, y, z = (float(v) for v in position)
    qx, qy, qz, qw = (float(v) for v in frames.quat_to_xyzw(q_wxyz))
    return Vector3(x=x, y=y, z=z), Quaternion(x=qx, y=qy, z=qz, w=qw)


def _pose_msg(position, q_wxyz):
    from foxglove.messages import Pose

    v, q = _vec_quat(position, q_wxyz)
    return Pose(position=v, orientation=q)


DEPTH_MANTISSA_BITS = 12


def round_mantissa(depth: np.ndarray, bits: int | None) -> np.ndarray:
    """float32 rounded to ``bits`` mantissa bits (relative error <= 2**-(bits+1)); inf/nan kept as they are.

    Depth is stored this way by default (12 bits: <= 0.012 %, 1 cm at 80 m — far below any depth
    network's or renderer's precision) because float32 noise in the low bits makes depth nearly
    incompressible: rounding lets lz4 shrink depth 3-5x, which keeps records a few hundred MB.
    ``None`` stores depth losslessly.
    """
    if bits is None or bits >= 23:
        return depth
    drop = 23 - bits
    u = depth.view(np.uint32)
    half = np.uint32(1 << (drop - 1))
    mask = np.uint32((0xFFFFFFFF << drop) & 0xFFFFFFFF)
    rounded = ((u + half) & mask).view(np.float32)
    return np.where(np.isfinite(depth), rounded, depth)


def encode_image(rgb: np.ndarray, encoding: str = "jpeg", quality: int = 90) -> bytes:
    """RGB uint8 -> JPEG/PNG bytes (OpenCV wants BGR)."""
    import cv2

    bgr = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
    if encoding == "jpeg":
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    elif encoding == "png":
        ok, buf = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    else:
        raise ValueError(f"image encoding {encoding!r}: expected 'jpeg' or 'png'")
    if not ok:
        raise ValueError("OpenCV could not encode the image")
    return buf.tobytes()


def decode_image(data: bytes) -> np.ndarray:
    """JPEG/PNG bytes -> RGB uint8."""
    import cv2

    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError("not a decodable JPEG/PNG image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


# ---------------------------------------------------------------------------
# Writer
# ---------------------------------------------------------------------------


class RecordWriter:
    """Writes one flight record on a background thread; every ``log_*`` returns at once.

    Arrays handed to ``log_*`` are owned by the writer from then on (not
    copied): pass fresh arrays, as cameras and models produce them.
    ``live`` (a :class:`~flights.live.LiveOptions`, or True for the defaults)
    also streams every channel over Foxglove's WebSocket server, behind the
    gate of :mod:`flights.live`.  ``block_when_full=True`` is for offline
    writers (replay, import, recovery) that must not lose a message.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        overwrite: bool = False,
        queue_size: int = 512,
        flush_interval_s: float = 0.5,
        compression: str = "lz4",
        depth_codec: str = "log16",
        depth_mantissa_bits: int | None = DEPTH_MANTISSA_BITS,
        image_encoding: str = "jpeg",
        jpeg_quality: int = 90,
        live: LiveOptions | bool | None = None,
        block_when_full: bool = False,
        channels: tuple[str, ...] = ("all",),
    ):
        import foxglove
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        if depth_codec not in record_codecs.DEPTH_CODECS:
            raise UserError(
                f"record.depth_codec {depth_codec!r}: expected one of {', '.join(record_codecs.DEPTH_CODECS)}"
            )
        self.path = Path(path)
        if self.path.exists() and not overwrite:
            raise UserError(f"{self.path}: already exists; choose another --out or remove it")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        comp = {"lz4": MCAPCompression.Lz4, "zstd": MCAPCompression.Zstd, "none": None}[compression]
        self._ctx = foxglove.Context()
        # chunk_size=None: chunks close only on our timed flush (or close), so
        # crash loss is bounded by time, not by how many bytes a chunk holds.
        opts = MCAPWriteOptions(compression=comp, chunk_size=None, compression_threads=0)
        keep = None
        if "all" not in channels:  # record.channels: topic patterns (fnmatch), e.g. ["/camera/*", "/pose"]
            import fnmatch

            patterns = tuple(channels)

            def keep(ch) -> bool:
                return any(fnmatch.fnmatchcase(ch.topic, p) for p in patterns)

        try:
            self._mcap = foxglove.open_mcap(
                self.path, allow_overwrite=overwrite, context=self._ctx, writer_options=opts, channel_filter=keep
            )
        except Exception as exc:  # foxglove raises its own error types for I/O
            raise UserError(f"{self.path}: cannot create the record ({exc})") from None
        self.image_encoding, self.jpeg_quality = image_encoding, jpeg_quality
        self.depth_codec = depth_codec
        self.depth_mantissa_bits = depth_mantissa_bits  # 32FC1 only
        self.flush_interval_s = flush_interval_s
        self._channels: dict[str, Any] = {}
        self._raw_schemas: dict[str, str] = {}  # topic -> schema name, for topics opened by log_raw
        self._queue: queue.Queue = queue.Queue(maxsize=queue_size)
        self._block = block_when_full  # offline work (replay, import) waits instead of dropping
        self.dropped = 0  # messages refused because the queue was full (or, once failed, never written)
        self.written = 0
        self._failed = threading.Event()  # the writer thread stopped on an error: nothing more reaches the file
        self.error: BaseException | None = None
        self._closed = False
        self._server = None
        if live:
            self._server = LiveServer(self._ctx, live if isinstance(live, LiveOptions) else LiveOptions())
        self._thread = threading.Thread(target=self._run, name="record-writer", daemon=True)
        self._thread.start()

    # -- public, non-blocking ------------------------------------------------

    @property
    def live_port(self) -> int | None:
        return self._server.port if self._server is not None else None

    def write_metadata(self, name: str, values: dict[str, Any]) -> None:
        """A metadata record; values become strings (non-strings as JSON)."""
        plain = {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in values.items()}
        self._put(("meta", name, plain))

    def log_image(self, t_ns: int, rgb: np.ndarray) -> None:
        self._put(("image", t_ns, rgb))

    def log_calibration(self, t_ns: int, intr: Intrinsics) -> None:
        self._put(("calib", t_ns, intr))

    def log_depth(self, model: str, t_ns: int, depth_m: np.ndarray) -> None:
        self._put(("depth", depth_topic(model), t_ns, depth_m))

    def log_truth_depth(self, t_ns: int, depth_m: np.ndarray) -> None:
        self._put(("depth", TOPIC_TRUTH_DEPTH, t_ns, depth_m))

    def log_depth_stats(self, model: str, t_ns: int, stats: dict) -> None:
        self._put(("json", stats_topic(model), "stats", t_ns, stats))

    def log_pose(self, t_ns: int, position_ned, q_ned_body, topic: str = TOPIC_POSE) -> None:
        self._put(("pose", topic, t_ns, position_ned, q_ned_body))

    def log_tf(self, t_ns: int, parent: str, child: str, translation, q_parent_child) -> None:
        self._put(("tf", t_ns, parent, child, translation, q_parent_child))

    def log_gps(self, t_ns: int, lat_deg: float, lon_deg: float, alt_m: float, h_acc_m: float | None = None) -> None:
        self._put(("gps", t_ns, lat_deg, lon_deg, alt_m, h_acc_m))

    def log_telemetry(self, t_ns: int, values: dict) -> None:
        self._put(("json", TOPIC_TELEMETRY, "telemetry", t_ns, values))

    def log_event(self, t_ns: int, kind: str, text: str, **extra) -> None:
        self._put(("json", TOPIC_EVENTS, "events", t_ns, {"kind": kind, "text": text, **extra}))

    def log_raw(self, raw: RawMessage) -> None:
        """Carry a message over from another record as it is (replay, recovery)."""
        self._put(("raw", raw.topic, raw.schema_name, raw.schema_encoding, raw.schema_data, raw.message_encoding,
                   raw.log_time_ns, raw.data, raw.channel_metadata))  # fmt: skip

    def flush(self) -> None:
        """Close the open chunk once what is queued so far is written (it then survives a crash)."""
        self._put(("flush",))

    def pending(self) -> int:
        return self._queue.qsize()

    @property
    def failed(self) -> bool:
        """True once writing has failed for good (a full disk, a removed drive): see :attr:`error`."""
        return self._failed.is_set()

    def close(self, timeout_s: float = 60.0) -> None:
        """Write what is queued, finish the file (summary + footer). Safe to call twice.

        Bounded whatever happened: a writer that failed has been discarding its queue, so the end marker
        always gets in, and the join has a timeout.  A failure is raised here as one UserError.
        """
        if self._closed:
            return
        self._closed = True
        deadline = time.monotonic() + timeout_s
        while self._thread.is_alive() and time.monotonic() < deadline:
            try:
                self._queue.put(None, timeout=0.2)
                break
            except queue.Full:
                continue
        self._thread.join(max(0.0, deadline - time.monotonic()))
        try:
            self._mcap.close()
        except Exception as exc:  # the file is as complete as the disk let it be
            self.error = self.error or exc
        finally:
            if self._server is not None:
                self._server.stop()
        if self.error is not None:
            raise UserError(
                f"{self._failure()}; it holds what was written before that — `uavdepth repair` it where there is space"
            )

    def __enter__(self) -> RecordWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- internals -------------------------------------------------------------

    def _put(self, item: tuple) -> None:
        if self._closed:
            raise RuntimeError("record writer is closed")
        if self._failed.is_set():
            if self._block:  # offline work (replay, import) must stop, not wait for a writer that is gone
                raise UserError(self._failure())
            self.dropped += 1
            return
        if not self._block:
            try:
                self._queue.put(item, block=False)
            except queue.Full:
                self.dropped += 1
            return
        while True:  # blocking, but never on a writer that has died meanwhile
            try:
                self._queue.put(item, timeout=0.2)
                return
            except queue.Full:
                if self._failed.is_set():
                    raise UserError(self._failure()) from None

    def _run(self) -> None:
        try:
            self._write_loop()
            return
        except BaseException as exc:  # an I/O error at a flush (disk full), or a PyO3 panic (a BaseException)
            self.error = self.error or exc
        self._failed.set()
        # Nothing more can reach the file: keep emptying the queue so no producer, and not close(), ever
        # waits on it, until close() puts its end marker.
        while self._queue.get() is not None:
            self.dropped += 1

    def _failure(self) -> str:
        return f"{self.path}: writing the record failed ({self.failure_reason()})"

    def failure_reason(self) -> str:
        """Why writing failed, in words: the OS error, and the disk's free space when it is (nearly) full."""
        reason = _io_reason(self.error)
        try:  # foxglove's flush error says only "I/O error from writing"; the disk says why
            free = shutil.disk_usage(self.path.parent).free
        except OSError:
            return reason
        return (
            f"no space left on the disk of {self.path.parent} ({free // 1024} KB free): {reason}"
            if free < 2**20
            else reason
        )

    def _write_loop(self) -> None:
        last_flush = time.monotonic()
        while True:
            timeout = max(0.01, self.flush_interval_s - (time.monotonic() - last_flush))
            try:
                item = self._queue.get(timeout=timeout)
            except queue.Empty:
                item = ()
            if item is None:
                return
            if item:
                try:
                    self._write(item)
                    self.written += 1
                except Exception as exc:  # keep the thread alive; report on close
                    self.error = exc
            if time.monotonic() - last_flush >= self.flush_interval_s:
                self._mcap.flush()  # closes the open chunk: everything so far survives a crash
                last_flush = time.monotonic()

    def _channel(self, topic: str, factory):
        ch = self._channels.get(topic)
        if ch is None:
            ch = self._channels[topic] = _Typed(factory())
        return ch

    def _write(self, item: tuple) -> None:
        import foxglove
        from foxglove import channels as fc
        from foxglove import messages as fm

        kind = item[0]
        ctx = self._ctx
        if kind == "image":
            _, t, rgb = item
            data = encode_image(rgb, self.image_encoding, self.jpeg_quality)
            ch = self._channel(TOPIC_IMAGE, lambda: fc.CompressedImageChannel(TOPIC_IMAGE, context=ctx))
            msg = fm.CompressedImage(timestamp=_stamp(t), frame_id=FRAME_CAMERA, data=data, format=self.image_encoding)
            ch.log(msg, log_time=int(t))
        elif kind == "calib":
            _, t, intr = item
            K = [intr.fx, 0.0, intr.cx, 0.0, intr.fy, intr.cy, 0.0, 0.0, 1.0]
            P = [intr.fx, 0.0, intr.cx, 0.0, 0.0, intr.fy, intr.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
            ch = self._channel(TOPIC_CALIBRATION, lambda: fc.CameraCalibrationChannel(TOPIC_CALIBRATION, context=ctx))
            msg = fm.CameraCalibration(
                timestamp=_stamp(t),
                frame_id=FRAME_CAMERA,
                width=int(intr.width),
                height=int(intr.height),
                distortion_model="plumb_bob",
                D=[float(d) for d in intr.distortion],
                K=K,
                R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                P=P,
            )
            ch.log(msg, log_time=int(t))
        elif kind == "depth":
            _, topic, t, depth = item
            # a topic carried over raw (a resumed replay) keeps the codec its messages already have
            codec = "32FC1" if self._raw_schemas.get(topic) == "foxglove.RawImage" else self.depth_codec
            if codec == "log16":
                data = record_codecs.encode_log16(depth)
                meta = record_codecs.log16_metadata()
                ch = self._channel(topic, lambda: fc.CompressedImageChannel(topic, context=ctx, metadata=meta))
                msg = fm.CompressedImage(timestamp=_stamp(t), frame_id=FRAME_CAMERA, data=data, format="png")
            else:
                d = round_mantissa(np.ascontiguousarray(depth, dtype=np.float32), self.depth_mantissa_bits)
                h, w = d.shape
                ch = self._channel(topic, lambda: fc.RawImageChannel(topic, context=ctx))
                msg = fm.RawImage(
                    timestamp=_stamp(t), frame_id=FRAME_CAMERA, width=w, height=h, encoding="32FC1", step=w * 4,
                    data=d.tobytes(),
                )  # fmt: skip
            ch.log(msg, log_time=int(t))
        elif kind == "pose":
            _, topic, t, p, q = item
            ch = self._channel(topic, lambda: fc.PoseInFrameChannel(topic, context=ctx))
            ch.log(fm.PoseInFrame(timestamp=_stamp(t), frame_id=FRAME_WORLD, pose=_pose_msg(p, q)), log_time=int(t))
        elif kind == "tf":
            _, t, parent, child, tr, q = item
            ch = self._channel(TOPIC_TF, lambda: fc.FrameTransformChannel(TOPIC_TF, context=ctx))
            v, r = _vec_quat(tr, q)
            msg = fm.FrameTransform(
                timestamp=_stamp(t), parent_frame_id=parent, child_frame_id=child, translation=v, rotation=r,
            )  # fmt: skip
            ch.log(msg, log_time=int(t))
        elif kind == "gps":
            _, t, lat, lon, alt, h_acc = item
            ch = self._channel(TOPIC_GPS, lambda: fc.LocationFixChannel(TOPIC_GPS, context=ctx))
            kw = {}
            if h_acc is not None:
                var = float(h_acc) ** 2
                kw = {
                    "position_covariance": [var, 0, 0, 0, var, 0, 0, 0, 4 * var],
                    "position_covariance_type": fm.LocationFixPositionCovarianceType.DiagonalKnown,
                }
            msg = fm.LocationFix(
                timestamp=_stamp(t), frame_id=FRAME_BODY, latitude=float(lat), longitude=float(lon),
                altitude=float(alt), **kw,
            )  # fmt: skip
            ch.log(msg, log_time=int(t))
        elif kind == "json":
            _, topic, schema_key, t, values = item
            ch = self._channel(
                topic, lambda: foxglove.Channel(topic, schema=_JSON_SCHEMAS[schema_key], message_encoding="json", context=ctx)
            )  # fmt: skip
            ch.log(json.dumps(_jsonable(values)).encode(), log_time=int(t))
        elif kind == "raw":
            _, topic, sname, senc, sdata, menc, t, data, meta = item

            def make():
                schema = foxglove.Schema(name=sname, encoding=senc, data=sdata) if sname else None
                return foxglove.Channel(topic, schema=schema, message_encoding=menc, context=ctx, metadata=meta or None)

            self._channel(topic, make).log(data, log_time=int(t))
            self._raw_schemas.setdefault(topic, sname)
        elif kind == "flush":
            self._mcap.flush()
        elif kind == "meta":
            _, name, values = item
            self._mcap.write_metadata(name, values)
        else:  # pragma: no cover - programming error
            raise ValueError(f"unknown record item {kind!r}")


class _Typed:
    """A channel that takes typed Foxglove messages even when it was opened raw (a carried-over topic).

    Replay and resume copy a topic's first messages as bytes, then log typed
    messages on the same topic; foxglove's raw ``Channel`` wants bytes, so
    typed messages are encoded for it (same protobuf schema).
    """

    def __init__(self, channel):
        import foxglove

        self.channel = channel
        self._raw = type(channel) is foxglove.Channel

    def log(self, msg, log_time: int) -> None:
        if self._raw and hasattr(msg, "encode"):
            msg = msg.encode()
        self.channel.log(msg, log_time=log_time)


def _io_reason(exc: BaseException | None) -> str:
    """The reason worth showing: foxglove's MCAP errors name the OS error deep inside their text."""
    text = str(exc)
    for reason in ("No space left on device", "Read-only file system", "Input/output error", "Disk quota exceeded"):
        if reason in text:
            return reason
    return text or type(exc).__name__


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, float) and not np.isfinite(v):
        return None
    return v


# ---------------------------------------------------------------------------
# Reader
# ---------------------------------------------------------------------------


@dataclass
class RawMessage:
    """One message as stored: its channel's topic/schema and the encoded bytes."""

    topic: str
    log_time_ns: int
    data: bytes
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str
    channel_id: int
    channel_metadata: dict = field(default_factory=dict)


@dataclass
class RecordedFrame:
    """Everything recorded about one camera frame (all share the capture time ``t_ns``)."""

    t_ns: int
    image_data: bytes
    image_format: str
    depths: dict[str, np.ndarray] = field(default_factory=dict)
    stats: dict[str, dict] = field(default_factory=dict)
    truth_depth: np.ndarray | None = None
    pose: tuple[np.ndarray, np.ndarray] | None = None  # (position NED, q NED<-body)
    truth_pose: tuple[np.ndarray, np.ndarray] | None = None
    index: int = 0

    @property
    def image(self) -> np.ndarray:
        return decode_image(self.image_data)


class RecordReader:
    """Reads a flight record, finished or not; errors are :class:`UserError` naming the file.

    ``complete`` is False for a file without its footer (a killed recorder);
    ``damage`` then says where reading stopped.  Metadata and the topic list
    come from one streaming pass made on open (cheap: it skips message
    decoding); message iteration makes its own pass.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.is_file():
            raise UserError(f"{self.path}: no such record")
        with open(self.path, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise UserError(f"{self.path}: not an MCAP flight record (bad magic); pass a .mcap written by uavdepth")
        self.metadata: dict[str, dict[str, str]] = {}
        self.topics: dict[str, int] = {}
        self.schemas_by_topic: dict[str, str] = {}
        self.complete = False
        self.damage: str | None = None
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self._scan()

    # -- summary -------------------------------------------------------------

    def _records(self) -> Iterator[Any]:
        """Every record of the file in order, stopping cleanly at a torn or corrupt tail."""
        from mcap.records import Footer
        from mcap.stream_reader import StreamReader

        with open(self.path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            reader = StreamReader(f, emit_chunks=False, record_size_limit=size + 1)
            try:
                for rec in reader.records:
                    if isinstance(rec, Footer):
                        self.complete = True
                    yield rec
            except Exception as exc:  # McapError, EOFError, ...; lz4/zstd raise their own types on a torn chunk
                self.damage = f"stopped reading at byte {f.tell()} of {size}: {type(exc).__name__}: {exc}"

    def _scan(self) -> None:
        from mcap.records import Channel, Message, Metadata, Schema

        schemas: dict[int, str] = {}
        channels: dict[int, str] = {}
        for rec in self._records():
            if isinstance(rec, Message):
                topic = channels.get(rec.channel_id)
                if topic is not None:
                    self.topics[topic] = self.topics.get(topic, 0) + 1
                t = rec.log_time
                self.start_ns = t if self.start_ns is None else min(self.start_ns, t)
                self.end_ns = t if self.end_ns is None else max(self.end_ns, t)
            elif isinstance(rec, Schema):
                schemas[rec.id] = rec.name
            elif isinstance(rec, Channel):
                channels[rec.id] = rec.topic
                self.schemas_by_topic[rec.topic] = schemas.get(rec.schema_id, "")
                self.topics.setdefault(rec.topic, 0)
            elif isinstance(rec, Metadata):
                self.metadata[rec.name] = dict(rec.metadata)
        if not self.topics and self.damage and not self.metadata:
            raise UserError(f"{self.path}: damaged MCAP with nothing readable ({self.damage})")

    @property
    def models(self) -> list[str]:
        """Depth models that have at least one depth message, in topic order."""
        return [m for t, n in self.topics.items() if n and (m := model_of_topic(t))]

    @property
    def has_truth(self) -> bool:
        return self.topics.get(TOPIC_TRUTH_DEPTH, 0) > 0

    @property
    def frame_count(self) -> int:
        return self.topics.get(TOPIC_IMAGE, 0)

    def meta_json(self, name: str, key: str, default: Any = None) -> Any:
        value = self.metadata.get(name, {}).get(key)
        if value is None:
            return default
        try:
            return json.loads(value)
        except json.JSONDecodeError:
            return value

    def camera(self) -> tuple[Intrinsics | None, frames.CameraMount | None]:
        """Intrinsics and mount from the ``camera`` metadata (intrinsics fall back to /camera/calibration)."""
        intr = mount = None
        m = self.metadata.get("camera", {})
        if "intrinsics" in m:
            intr = Intrinsics.from_dict(json.loads(m["intrinsics"]))
        if "mount" in m:
            mount = frames.CameraMount.from_dict(json.loads(m["mount"]))
        if intr is None:
            for msg in self.messages([TOPIC_CALIBRATION]):
                c = msg.decoded
                intr = Intrinsics(c.width, c.height, c.K[0], c.K[4], c.K[2], c.K[5], tuple(c.D))
                break
        return intr, mount

    def require_frames(self, action: str) -> None:
        """A :class:`UserError` when the record holds no camera frame: there is nothing to ``action``."""
        if self.frame_count == 0:
            raise UserError(
                f"{self.path}: the record has no camera frames (/camera/image is empty); nothing to {action}"
                + (f" (the file is damaged or unfinished: {self.damage})" if self.damage else "")
            )
        schema = self.schemas_by_topic.get(TOPIC_IMAGE, "")
        if schema != "foxglove.CompressedImage":
            raise UserError(
                f"{self.path}: /camera/image has schema {schema or '(none: schemaless JSON)'!r}, not "
                f"foxglove.CompressedImage; it is not a camera channel uavdepth can {action}"
            )

    def describe(self) -> str:
        state = "complete" if self.complete else f"unfinished ({self.damage or 'no footer'})"
        return f"{self.path}: {self.frame_count} frames, {len(self.topics)} topics, {state}"

    # -- messages ------------------------------------------------------------

    def raw_messages(self, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
        """Messages in file order (not necessarily log-time order)."""
        from mcap.records import Channel, Message, Schema

        want = set(topics) if topics is not None else None
        schemas: dict[int, Any] = {}
        channels: dict[int, Any] = {}
        for rec in self._records():
            if isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is None or (want is not None and ch.topic not in want):
                    continue
                s = schemas.get(ch.schema_id)
                yield RawMessage(
                    ch.topic, rec.log_time, rec.data, s.name if s else "", s.encoding if s else "",
                    s.data if s else b"", ch.message_encoding, ch.id, dict(ch.metadata),
                )  # fmt: skip
            elif isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[DecodedMessage]:
        decoder = _Decoder()
        for raw in self.raw_messages(topics):
            yield DecodedMessage(raw, decoder)

    def _depth(self, msg: DecodedMessage) -> np.ndarray:
        try:
            return depth_from_msg(msg.decoded, msg.raw.channel_metadata)
        except UserError as exc:
            raise UserError(f"{self.path}: {msg.topic} at log time {msg.log_time_ns} ns: {exc}") from None

    def sorted_raw_messages(self, topics: Iterable[str] | None = None, window_ns: int = 10_000_000_000) -> Iterator[RawMessage]:  # fmt: skip
        """Messages in log-time order, assuming none is written more than ``window_ns`` late.

        The recorder writes a frame's depth after its image (inference takes
        time), so file order is log-time order only up to a few seconds.
        """
        heap: list[tuple[int, int, RawMessage]] = []
        newest = None
        for i, raw in enumerate(self.raw_messages(topics)):
            heapq.heappush(heap, (raw.log_time_ns, i, raw))
            newest = raw.log_time_ns if newest is None else max(newest, raw.log_time_ns)
            while heap and heap[0][0] < newest - window_ns:
                yield heapq.heappop(heap)[2]
        while heap:
            yield heapq.heappop(heap)[2]

    def frames(self, models: Iterable[str] | None = None, every: int = 1, truth: bool = True) -> Iterator[RecordedFrame]:  # fmt: skip
        """Camera frames in capture order, each with the depth/pose/truth recorded at its capture time."""
        models = list(self.models if models is None else models)
        topics = {TOPIC_IMAGE, TOPIC_POSE, TOPIC_TRUTH_POSE}
        if truth:
            topics.add(TOPIC_TRUTH_DEPTH)
        for m in models:
            topics |= {depth_topic(m), stats_topic(m)}
        decoder = _Decoder()  # one for the whole pass: building a protobuf decoder is costly
        index = 0

        def build(group: dict[str, RawMessage], index: int) -> RecordedFrame:
            img_raw = group.pop(TOPIC_IMAGE)
            img = DecodedMessage(img_raw, decoder).decoded
            frame = RecordedFrame(img_raw.log_time_ns, bytes(img.data), img.format, index=index)
            for topic, raw in group.items():
                msg = DecodedMessage(raw, decoder)
                if topic == TOPIC_POSE:
                    frame.pose = pose_from_msg(msg.decoded)
                elif topic == TOPIC_TRUTH_POSE:
                    frame.truth_pose = pose_from_msg(msg.decoded)
                elif topic == TOPIC_TRUTH_DEPTH:
                    frame.truth_depth = self._depth(msg)
                elif topic.endswith("/stats"):
                    frame.stats[topic[len(DEPTH_PREFIX) : -len("/stats")]] = msg.decoded
                else:
                    frame.depths[topic[len(DEPTH_PREFIX) :]] = self._depth(msg)
            return frame

        # Group the time-sorted stream by log time: one group per capture time.
        group_t = None
        group: dict[str, RawMessage] = {}
        for raw in self.sorted_raw_messages(topics):
            if raw.log_time_ns != group_t:
                if TOPIC_IMAGE in group:
                    if index % every == 0:
                        yield build(group, index)
                    index += 1
                group_t, group = raw.log_time_ns, {}
            group[raw.topic] = raw
        if TOPIC_IMAGE in group and index % every == 0:
            yield build(group, index)


class DecodedMessage:
    """A :class:`RawMessage` with ``decoded`` (a protobuf object or a dict for JSON), decoded on first use."""

    def __init__(self, raw: RawMessage, decoder: _Decoder):
        self.raw, self._decoder, self._decoded = raw, decoder, None

    @property
    def topic(self) -> str:
        return self.raw.topic

    @property
    def log_time_ns(self) -> int:
        return self.raw.log_time_ns

    @property
    def decoded(self) -> Any:
        if self._decoded is None:
            self._decoded = self._decoder.decode(self.raw)
        return self._decoded


class _Decoder:
    """Protobuf (Foxglove schemas, built from the file's own descriptors) and JSON decoding."""

    def __init__(self):
        from mcap_protobuf.decoder import DecoderFactory

        self._factory = DecoderFactory()
        self._by_schema: dict[bytes, Any] = {}

    def decode(self, raw: RawMessage) -> Any:
        if raw.message_encoding == "json":
            return json.loads(raw.data)
        if raw.message_encoding == "protobuf":
            fn = self._by_schema.get(raw.schema_data)
            if fn is None:
                from mcap.records import Schema

                schema = Schema(id=len(self._by_schema) + 1, name=raw.schema_name, encoding=raw.schema_encoding, data=raw.schema_data)  # fmt: skip
                fn = self._by_schema[raw.schema_data] = self._factory.decoder_for("protobuf", schema)
            return fn(raw.data)
        raise UserError(f"topic {raw.topic}: cannot decode message encoding {raw.message_encoding!r}")


def depth_from_msg(msg, channel_metadata: dict | None = None) -> np.ndarray:
    """A depth message -> H x W float32 metres: a log16 CompressedImage (codec named in ``channel_metadata``) or a RawImage 32FC1."""
    if msg.DESCRIPTOR.full_name == "foxglove.CompressedImage":
        codec = record_codecs.codec_of(channel_metadata)
        if codec is None:
            raise UserError(
                "depth CompressedImage without a depth_codec in its channel metadata; cannot tell its units"
            )
        if msg.format.lower() != "png":
            raise UserError(f"depth CompressedImage has format {msg.format!r}; expected png")
        return record_codecs.decode_log16(msg.data, codec)
    if getattr(msg, "encoding", None) != "32FC1":
        raise UserError(f"depth image has encoding {getattr(msg, 'encoding', None)!r}; expected 32FC1 or a log16 PNG")
    if msg.step < msg.width * 4 or len(msg.data) < msg.step * msg.height:
        raise UserError(
            f"depth RawImage 32FC1 {msg.width}x{msg.height} (step {msg.step}) holds only {len(msg.data)} bytes"
        )
    arr = np.frombuffer(msg.data, dtype=np.float32, count=msg.step * msg.height // 4)
    return arr.reshape(msg.height, msg.step // 4)[:, : msg.width]


def pose_from_msg(msg) -> tuple[np.ndarray, np.ndarray]:
    """A PoseInFrame -> (position NED, quaternion w, x, y, z)."""
    p, o = msg.pose.position, msg.pose.orientation
    return np.array([p.x, p.y, p.z]), np.array([o.w, o.x, o.y, o.z])


def recover(src: str | Path, dst: str | Path) -> RecordReader:
    """Copy every readable message and metadata of ``src`` into a finalized record ``dst``."""
    reader = RecordReader(src)
    with RecordWriter(dst, block_when_full=True) as w:
        for name, values in reader.metadata.items():
            w.write_metadata(name, values)
        for raw in reader.raw_messages():
            w.log_raw(raw)
    return reader


__all__ = [
    "RecordReader",
    "RecordWriter",
    "RecordedFrame",
    "decode_image",
    "depth_from_msg",
    "depth_topic",
    "encode_image",
    "model_of_topic",
    "pose_from_msg",
    "recover",
    "stats_topic",
]
