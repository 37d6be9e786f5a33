"""Reading a flight record, finished or cut short: :class:`RecordReader` and the frames and messages it yields.

The reader streams the file record by record instead of trusting its summary,
so an unfinished file reads up to its last complete chunk (see
:mod:`flights.record`).  mcap and its protobuf decoder are imported where a
file is read, not at module level, so the CLI and the writer do not load them.
"""

from __future__ import annotations

import heapq
import json
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flights.common import frames
from flights.common.errors import UserError
from flights.common.types import Intrinsics
from flights.record import codecs
from flights.record.schema import (
    DEPTH_PREFIX,
    TOPIC_CALIBRATION,
    TOPIC_IMAGE,
    TOPIC_POSE,
    TOPIC_TRUTH_DEPTH,
    TOPIC_TRUTH_POSE,
    depth_topic,
    model_of_topic,
    stats_topic,
)

MCAP_MAGIC = b"\x89MCAP0\r\n"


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
        return codecs.decode_image(self.image_data)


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
        decoder = MessageDecoder()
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
        decoder = MessageDecoder()  # one for the whole pass: building a protobuf decoder is costly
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

    def __init__(self, raw: RawMessage, decoder: MessageDecoder):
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


class MessageDecoder:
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
    """A depth message -> H x W float32 metres: a log16z or log16 CompressedImage (codec named in ``channel_metadata``)
    or a RawImage 32FC1."""
    if msg.DESCRIPTOR.full_name == "foxglove.CompressedImage":
        codec = codecs.codec_of(channel_metadata)
        if codec is None:
            raise UserError(
                "depth CompressedImage without a depth_codec in its channel metadata; cannot tell its units"
            )
        expected = codecs.LOG16Z_FORMAT if codec.get("name") == "log16z" else "png"
        if msg.format.lower() != expected:
            raise UserError(f"depth CompressedImage has format {msg.format!r}; its codec {codec.get('name')!r} writes {expected}")  # fmt: skip
        return codecs.decode_log16(msg.data, codec)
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


__all__ = ["DecodedMessage", "RawMessage", "RecordReader", "RecordedFrame", "depth_from_msg", "pose_from_msg"]
