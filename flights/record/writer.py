"""Writing a flight record: :class:`RecordWriter`, its background thread, and what it says when writing fails.

How the thread, its queue and the timed chunk flushes bound what a crash can
lose is told in :mod:`flights.record`; its channels and messages are made in
:mod:`flights.record.channels`, a failure's words in :mod:`flights.record.failures`.  foxglove-sdk is imported where the
writer opens its file, not at module level, so commands that only read
records (or only build the CLI) do not load it.
"""

from __future__ import annotations

import fnmatch
import json
import queue
import shutil
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flights.common.errors import UserError
from flights.common.jsonable import jsonable
from flights.common.types import Intrinsics
from flights.live import LiveOptions, LiveServer
from flights.record import codecs
from flights.record.channels import (
    LiveRated,
    TypedChannel,
    calibration_msg,
    depth_msg,
    json_channel,
    live_image_msg,
    location_fix_msg,
    pose_channel,
    preview_msg,
    route_msg,
    standard_channels,
)
from flights.record.failures import io_reason, quiet_mcap_sink_warnings
from flights.record.schema import (
    FRAME_CAMERA,
    FRAME_WORLD,
    PREVIEW_SUFFIX,
    TOPIC_CALIBRATION,
    TOPIC_EVENTS,
    TOPIC_GPS,
    TOPIC_IMAGE,
    TOPIC_POSE,
    TOPIC_ROUTE,
    TOPIC_TELEMETRY,
    TOPIC_TF,
    TOPIC_TRUTH_DEPTH,
    depth_topic,
    pose_msg,
    preview_topic,
    stamp,
    stats_topic,
    vec_quat,
)

if TYPE_CHECKING:  # the reader's type, named only in a hint: the writer does not need the reader loaded
    from flights.record.reader import RawMessage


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
        depth_codec: str = "log16z",
        depth_preview_hz: float = 0.0,
        depth_mantissa_bits: int | None = codecs.DEPTH_MANTISSA_BITS,
        image_encoding: str = "jpeg",
        jpeg_quality: int = 90,
        live: LiveOptions | bool | None = None,
        block_when_full: bool = False,
        channels: tuple[str, ...] = ("all",),
    ):
        import foxglove
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        if depth_codec not in codecs.DEPTH_CODECS:
            raise UserError(f"record.depth_codec {depth_codec!r}: expected one of {', '.join(codecs.DEPTH_CODECS)}")
        self.path = Path(path)
        # Added to every time given to a log_* method (not to log_raw's, already a record's): fly sets it so
        # that log times are wall-clock epoch nanoseconds (Foxglove shows the flight's date and time) while
        # the flight itself runs on its own clock.  0: log times are the caller's times as they are.
        self.time_offset_ns = 0
        if self.path.exists() and not overwrite:
            raise UserError(f"{self.path}: already exists; choose another --out or remove it")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        comp = {"lz4": MCAPCompression.Lz4, "zstd": MCAPCompression.Zstd, "none": None}[compression]
        self._ctx = foxglove.Context()
        quiet_mcap_sink_warnings()  # a full disk is reported once, by this writer (flights.record.failures)
        # chunk_size=None: chunks close only on our timed flush (or close): crash loss is bounded by time, not size
        opts = MCAPWriteOptions(compression=comp, chunk_size=None, compression_threads=0)
        keep = None
        if "all" not in channels:  # record.channels: topic patterns (fnmatch), e.g. ["/camera/*", "/pose"]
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
        # A colourised JPEG of each depth channel at most this often in log time (0: none), for eyes:
        # Foxglove's image panel cannot show log16z, and a grey PNG of a log code is no picture either.
        self.depth_preview_hz = float(depth_preview_hz)
        self._last_preview: dict[str, int] = {}
        self._camera_size: tuple[int, int] | None = None  # the last calibration's (w, h): previews take its aspect
        self.depth_mantissa_bits = depth_mantissa_bits  # 32FC1 only
        self.flush_interval_s = flush_interval_s
        self._channels: dict[str, Any] = {}
        self._raw_codecs: dict[str, str] = {}  # topic -> depth codec name, for depth topics opened by log_raw
        self._queue: queue.Queue = queue.Queue(maxsize=queue_size)
        self._block = block_when_full  # offline work (replay, import) waits instead of dropping
        self.dropped = 0  # messages refused because the queue was full (or, once failed, never written)
        self.written = 0
        self._failed = threading.Event()  # the writer thread stopped on an error: nothing more reaches the file
        self.error: BaseException | None = None
        self._closed = False
        self._server = None
        # live view: the channels every flight has are advertised now, so a viewer that is already connected has
        # subscribed to them before their first message (a one-off one — the route, a mission event — would
        # otherwise go out while its subscription is still on the way)
        self._live_ready: dict[str, Any] = {}
        if live:
            self._server = LiveServer(live if isinstance(live, LiveOptions) else LiveOptions())
            self._live_ready = {topic: make(self._server.context) for topic, make in standard_channels().items()}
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

    def log_image(self, t_ns: int, rgb: np.ndarray, encode_here: bool = False) -> None:
        """``encode_here``: encode on the calling thread, so the writer's thread only writes the bytes (see Flight)."""
        data = _try(codecs.encode_image, rgb, self.image_encoding, self.jpeg_quality) if encode_here else None
        self._put(("image", t_ns + self.time_offset_ns, rgb, data))

    def log_calibration(self, t_ns: int, intr: Intrinsics) -> None:
        self._put(("calib", t_ns + self.time_offset_ns, intr))

    def log_depth(self, model: str, t_ns: int, depth_m: np.ndarray) -> None:
        self._put(("depth", depth_topic(model), t_ns + self.time_offset_ns, depth_m, None))

    def log_truth_depth(self, t_ns: int, depth_m: np.ndarray, encode_here: bool = False) -> None:
        t = t_ns + self.time_offset_ns
        made = _try(self._depth_msg, TOPIC_TRUTH_DEPTH, t, depth_m) if encode_here else None
        self._put(("depth", TOPIC_TRUTH_DEPTH, t, depth_m, made))

    def log_depth_stats(self, model: str, t_ns: int, stats: dict) -> None:
        self._put(("json", stats_topic(model), "stats", t_ns + self.time_offset_ns, stats))

    def log_pose(self, t_ns: int, position_ned, q_ned_body, topic: str = TOPIC_POSE) -> None:
        self._put(("pose", topic, t_ns + self.time_offset_ns, position_ned, q_ned_body))

    def log_tf(self, t_ns: int, parent: str, child: str, translation, q_parent_child) -> None:
        self._put(("tf", t_ns + self.time_offset_ns, parent, child, translation, q_parent_child))

    def log_gps(self, t_ns: int, lat_deg: float, lon_deg: float, alt_m: float, h_acc_m: float | None = None) -> None:
        self._put(("gps", t_ns + self.time_offset_ns, lat_deg, lon_deg, alt_m, h_acc_m))

    def log_telemetry(self, t_ns: int, values: dict) -> None:
        self._put(("json", TOPIC_TELEMETRY, "telemetry", t_ns + self.time_offset_ns, values))

    def log_event(self, t_ns: int, kind: str, text: str, **extra) -> None:
        self._put(("json", TOPIC_EVENTS, "events", t_ns + self.time_offset_ns, {"kind": kind, "text": text, **extra}))

    def log_route(self, t_ns: int, points_ned, labels: list[str] | None = None) -> None:
        """The planned path (N x 3 NED metres at home) with a label per corner, for Foxglove's 3D panel."""
        pts = np.asarray(points_ned, dtype=float).reshape(-1, 3)
        self._put(("route", t_ns + self.time_offset_ns, pts, list(labels or [])))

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
        reason = io_reason(self.error)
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
        """The topic's channel: ``factory(context)`` makes it in the record's context (and in the live view's)."""
        ch = self._channels.get(topic)
        if ch is None:
            live = None
            if self._server is not None:
                made = self._live_ready.pop(topic, None) or factory(self._server.context)
                live = LiveRated(TypedChannel(made), self._server.options.interval_s(topic))
            ch = self._channels[topic] = TypedChannel(factory(self._ctx), live)
        return ch

    def _write(self, item: tuple) -> None:
        import foxglove
        from foxglove import messages as fm

        kind = item[0]
        std = standard_channels()
        live = self._server.options if self._server is not None and self._server.options.reencodes_images else None
        if kind == "image":
            _, t, rgb, data = item
            data = data or codecs.encode_image(rgb, self.image_encoding, self.jpeg_quality)
            ch = self._channel(TOPIC_IMAGE, std[TOPIC_IMAGE])
            msg = fm.CompressedImage(timestamp=stamp(t), frame_id=FRAME_CAMERA, data=data, format=self.image_encoding)
            ch.log(
                msg,
                log_time=int(t),
                live_msg=(lambda: live_image_msg(t, rgb, live, self.jpeg_quality)) if live else None,
            )
        elif kind == "calib":
            _, t, intr = item
            self._camera_size = (int(intr.width), int(intr.height))
            ch = self._channel(TOPIC_CALIBRATION, std[TOPIC_CALIBRATION])
            live_msg = None
            if live:  # the live view's images are resized: so is the calibration Foxglove projects them with
                live_msg = lambda: calibration_msg(t, intr.scaled(*live.live_image_size(intr.width, intr.height)))  # noqa: E731
            ch.log(calibration_msg(t, intr), log_time=int(t), live_msg=live_msg)
        elif kind == "depth":
            _, topic, t, depth, made = item
            msg, factory = made or self._depth_msg(topic, t, depth)
            self._channel(topic, factory).log(msg, log_time=int(t))
            if (
                self.depth_preview_hz > 0
                and t - self._last_preview.get(topic, -(1 << 62)) >= 1e9 / self.depth_preview_hz
            ):
                self._last_preview[topic] = int(t)
                self._write_preview(topic, int(t), depth)
        elif kind == "pose":
            _, topic, t, p, q = item
            ch = self._channel(topic, pose_channel(topic))
            ch.log(fm.PoseInFrame(timestamp=stamp(t), frame_id=FRAME_WORLD, pose=pose_msg(p, q)), log_time=int(t))
        elif kind == "tf":
            _, t, parent, child, tr, q = item
            ch = self._channel(TOPIC_TF, std[TOPIC_TF])
            v, r = vec_quat(tr, q)
            msg = fm.FrameTransform(
                timestamp=stamp(t), parent_frame_id=parent, child_frame_id=child, translation=v, rotation=r,
            )  # fmt: skip
            ch.log(msg, log_time=int(t))
        elif kind == "gps":
            _, t, lat, lon, alt, h_acc = item
            self._channel(TOPIC_GPS, std[TOPIC_GPS]).log(location_fix_msg(t, lat, lon, alt, h_acc), log_time=int(t))
        elif kind == "json":
            _, topic, schema_key, t, values = item
            ch = self._channel(topic, json_channel(topic, schema_key))
            ch.log(json.dumps(jsonable(values)).encode(), log_time=int(t))
        elif kind == "route":
            _, t, pts, labels = item
            ch = self._channel(TOPIC_ROUTE, std[TOPIC_ROUTE])
            ch.log(route_msg(t, pts, labels), log_time=int(t))
        elif kind == "raw":
            _, topic, sname, senc, sdata, menc, t, data, meta = item

            def make(c):
                schema = foxglove.Schema(name=sname, encoding=senc, data=sdata) if sname else None
                return foxglove.Channel(topic, schema=schema, message_encoding=menc, context=c, metadata=meta or None)

            self._channel(topic, make).log(data, log_time=int(t))
            if topic not in self._raw_codecs:
                named = codecs.codec_of(meta) if meta else None
                if named is not None or sname == "foxglove.RawImage":
                    self._raw_codecs[topic] = named["name"] if named else "32FC1"
            if topic.endswith(PREVIEW_SUFFIX):
                self._last_preview[topic[: -len(PREVIEW_SUFFIX)]] = int(t)
        elif kind == "flush":
            self._mcap.flush()
        elif kind == "meta":
            _, name, values = item
            self._mcap.write_metadata(name, values)
            if name == "camera" and "intrinsics" in values:  # a replay copies this before any depth map
                i = json.loads(values["intrinsics"])
                self._camera_size = (int(i["width"]), int(i["height"]))
        else:  # pragma: no cover - programming error
            raise ValueError(f"unknown record item {kind!r}")

    def _depth_msg(self, topic: str, t: int, depth: np.ndarray):
        """The depth map's message and channel factory, in the topic's codec."""
        # a topic carried over raw (a resumed replay) keeps the codec its messages already have
        codec = self._raw_codecs.get(topic, self.depth_codec)
        return depth_msg(topic, t, depth, codec, self.depth_mantissa_bits)

    def _write_preview(self, topic: str, t: int, depth: np.ndarray) -> None:
        from foxglove import channels as fc

        name = preview_topic(topic)
        meta = {"preview_of": topic}  # says what it shows (and that it is no camera frame)
        ch = self._channel(name, lambda c: fc.CompressedImageChannel(name, context=c, metadata=meta))
        ch.log(preview_msg(t, depth, self._camera_size), log_time=t)


def _try(encode, *args):
    """``encode(*args)``, or None where it fails: the writer's thread then meets the error and reports it as always."""
    try:
        return encode(*args)
    except Exception:
        return None


__all__ = ["RecordWriter"]
