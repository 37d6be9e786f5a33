"""The Foxglove channels and messages a record is made of, which the live view mirrors.

* :func:`standard_channels`: the channel of each topic every flight writes (one
  factory per topic, ``factory(context)``), used for the record and, made up
  front, for the live view;
* message builders: camera calibration, the planned route as a SceneUpdate,
  a depth map's colourised JPEG preview, the live view's resized camera image;
* :class:`TypedChannel` (typed messages on a channel opened raw) and
  :class:`LiveRated` (the live view's rate-limited copy of a channel).

foxglove-sdk is imported inside each function, so importing this module does not load it.
"""

from __future__ import annotations

import functools
import time
from typing import TYPE_CHECKING

import numpy as np

from flights.common.types import Intrinsics
from flights.record import codecs
from flights.record.schema import (
    FRAME_BODY,
    FRAME_CAMERA,
    FRAME_WORLD,
    JSON_SCHEMAS,
    TOPIC_CALIBRATION,
    TOPIC_EVENTS,
    TOPIC_GPS,
    TOPIC_IMAGE,
    TOPIC_POSE,
    TOPIC_ROUTE,
    TOPIC_TELEMETRY,
    TOPIC_TF,
    TOPIC_TRUTH_DEPTH,
    pose_msg,
    stamp,
)

if TYPE_CHECKING:
    from flights.live import LiveOptions


def calibration_msg(t: int, intr: Intrinsics):
    from foxglove import messages as fm

    return fm.CameraCalibration(
        timestamp=stamp(t),
        frame_id=FRAME_CAMERA,
        width=int(intr.width),
        height=int(intr.height),
        distortion_model="plumb_bob",
        D=[float(d) for d in intr.distortion],
        K=[intr.fx, 0.0, intr.cx, 0.0, intr.fy, intr.cy, 0.0, 0.0, 1.0],
        R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P=[intr.fx, 0.0, intr.cx, 0.0, 0.0, intr.fy, intr.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    )


ROUTE_RGBA = (0.1, 0.8, 1.0, 0.9)  # the planned path: cyan, as QGroundControl draws a mission


def route_msg(t: int, pts: np.ndarray, labels: list[str]):
    """The route as one SceneUpdate entity in the world frame: a line through its corners, a ball and a label at each."""
    from foxglove import messages as fm

    colour = fm.Color(r=ROUTE_RGBA[0], g=ROUTE_RGBA[1], b=ROUTE_RGBA[2], a=ROUTE_RGBA[3])
    at = [pose_msg(p, (1.0, 0.0, 0.0, 0.0)) for p in pts]
    entity = fm.SceneEntity(
        timestamp=stamp(t),
        frame_id=FRAME_WORLD,
        id="route",
        frame_locked=True,
        lines=[fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip, pose=pose_msg((0, 0, 0), (1, 0, 0, 0)),
                                thickness=3.0, scale_invariant=True, color=colour,
                                points=[fm.Point3(x=float(x), y=float(y), z=float(z)) for x, y, z in pts])],
        spheres=[fm.SpherePrimitive(pose=p, size=fm.Vector3(x=1.5, y=1.5, z=1.5), color=colour) for p in at],
        texts=[fm.TextPrimitive(pose=p, billboard=True, font_size=14.0, scale_invariant=True, color=colour, text=label)
               for p, label in zip(at, labels)],
    )  # fmt: skip
    return fm.SceneUpdate(entities=[entity])


PREVIEW_MAX_WIDTH = 320  # a depth preview's largest width (px); 640x192 maps preview at 320x96
PREVIEW_JPEG_QUALITY = 80  # ~4-5 KB a preview at 320x96 (the demo's truth and RTS-Mono-XS depth)


def json_channel(topic: str, schema_key: str):
    import foxglove

    return lambda c: foxglove.Channel(topic, schema=JSON_SCHEMAS[schema_key], message_encoding="json", context=c)


def pose_channel(topic: str):
    from foxglove import channels as fc

    return lambda c: fc.PoseInFrameChannel(topic, context=c)


@functools.cache
def standard_channels() -> dict:
    """topic -> channel factory (``factory(context)``) of the topics every flight writes, in the record and live."""
    from foxglove import channels as fc

    return {
        TOPIC_IMAGE: lambda c: fc.CompressedImageChannel(TOPIC_IMAGE, context=c),
        TOPIC_CALIBRATION: lambda c: fc.CameraCalibrationChannel(TOPIC_CALIBRATION, context=c),
        TOPIC_TF: lambda c: fc.FrameTransformChannel(TOPIC_TF, context=c),
        TOPIC_POSE: pose_channel(TOPIC_POSE),
        TOPIC_GPS: lambda c: fc.LocationFixChannel(TOPIC_GPS, context=c),
        TOPIC_TELEMETRY: json_channel(TOPIC_TELEMETRY, "telemetry"),
        TOPIC_EVENTS: json_channel(TOPIC_EVENTS, "events"),
        TOPIC_ROUTE: lambda c: fc.SceneUpdateChannel(TOPIC_ROUTE, context=c),
    }


class TypedChannel:
    """A channel that takes typed Foxglove messages even when it was opened raw (a carried-over topic).

    Replay and resume copy a topic's first messages as bytes, then log typed
    messages on the same topic; foxglove's raw ``Channel`` wants bytes, so
    typed messages are encoded for it (same protobuf schema).
    """

    def __init__(self, channel, live: LiveRated | None = None):
        import foxglove

        self.channel = channel
        self.live = live
        self._raw = type(channel) is foxglove.Channel

    def log(self, msg, log_time: int, live_msg=None) -> None:
        """``live_msg``: a callable making the live view's own version of ``msg`` (made only when one is sent)."""
        if self.live is not None:
            self.live.log(live_msg or msg, log_time)
        if self._raw and hasattr(msg, "encode"):
            msg = msg.encode()
        self.channel.log(msg, log_time=log_time)


class LiveRated:
    """The live view's copy of a channel, at most one message per ``interval_s`` of wall time (0: every one).

    The record keeps every message; a radio link to the ground station gets the rate the user chose
    (``--live-rate``), so heavy channels (images, depth) do not crowd out telemetry in the SDK's backlog.
    """

    def __init__(self, channel: TypedChannel, interval_s: float):
        self.channel, self.interval_s, self._next = channel, interval_s, 0.0

    def log(self, msg, log_time: int) -> None:
        """``msg`` a message, or a callable that makes it (called only when it is sent)."""
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + self.interval_s
        self.channel.log(msg() if callable(msg) else msg, log_time)


def location_fix_msg(t: int, lat: float, lon: float, alt: float, h_acc: float | None):
    """A GPS fix; ``h_acc`` (m, 1 sigma) as a diagonal covariance, vertical twice the horizontal sigma."""
    from foxglove import messages as fm

    kw = {}
    if h_acc is not None:
        var = float(h_acc) ** 2
        kw = {
            "position_covariance": [var, 0, 0, 0, var, 0, 0, 0, 4 * var],
            "position_covariance_type": fm.LocationFixPositionCovarianceType.DiagonalKnown,
        }
    return fm.LocationFix(timestamp=stamp(t), frame_id=FRAME_BODY, latitude=float(lat), longitude=float(lon),
                          altitude=float(alt), **kw)  # fmt: skip


def depth_msg(topic: str, t: int, depth: np.ndarray, codec: str, mantissa_bits: int | None):
    """A depth map as ``codec`` stores it: (the message, the factory of its channel)."""
    from foxglove import channels as fc
    from foxglove import messages as fm

    if codec == "log16z":
        level = codecs.LOG16Z_TRUTH_ZSTD_LEVEL if topic == TOPIC_TRUTH_DEPTH else codecs.LOG16Z_ZSTD_LEVEL
        data, fmt = codecs.encode_log16z(depth, level), codecs.LOG16Z_FORMAT
    elif codec == "log16":
        data, fmt = codecs.encode_log16(depth), "png"
    else:
        d = codecs.round_mantissa(np.ascontiguousarray(depth, dtype=np.float32), mantissa_bits)
        h, w = d.shape
        msg = fm.RawImage(timestamp=stamp(t), frame_id=FRAME_CAMERA, width=w, height=h, encoding="32FC1",
                          step=w * 4, data=d.tobytes())  # fmt: skip
        return msg, lambda c: fc.RawImageChannel(topic, context=c)
    meta = codecs.log16_metadata(name=codec)
    msg = fm.CompressedImage(timestamp=stamp(t), frame_id=FRAME_CAMERA, data=data, format=fmt)
    return msg, lambda c: fc.CompressedImageChannel(topic, context=c, metadata=meta)


def preview_msg(t: int, depth: np.ndarray, camera_size: tuple[int, int] | None = None):
    """A depth map as the colourised JPEG Foxglove's image panel shows: at most PREVIEW_MAX_WIDTH wide.

    ``camera_size`` (w, h) gives the picture the camera's aspect: a model's map is stored at its network's
    size (320x96 for a 480x270 camera), and its preview should sit beside the camera image undistorted.
    """
    from foxglove import messages as fm

    from flights.common.depth_colours import colourize_depth

    rgb, _, _ = colourize_depth(depth)
    h, w = rgb.shape[:2]
    width = min(w, PREVIEW_MAX_WIDTH)  # a picture for eyes: half of 640x192 is plenty, and 2.4x fewer bytes
    height = max(1, round(width * (camera_size[1] / camera_size[0] if camera_size else h / w)))
    if (width, height) != (w, h):
        import cv2

        interp = cv2.INTER_AREA if width < w and height < h else cv2.INTER_LINEAR
        rgb = cv2.resize(rgb, (width, height), interpolation=interp)
    data = codecs.encode_image(rgb, "jpeg", PREVIEW_JPEG_QUALITY)
    return fm.CompressedImage(timestamp=stamp(t), frame_id=FRAME_CAMERA, data=data, format="jpeg")


def live_image_msg(t: int, rgb: np.ndarray, live: LiveOptions, default_quality: int):
    """The live view's copy of a camera image: resized and JPEG-encoded as ``live`` says."""
    from foxglove import messages as fm

    size = live.live_image_size(rgb.shape[1], rgb.shape[0])
    if size != (rgb.shape[1], rgb.shape[0]):
        import cv2

        rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
    quality = live.jpeg_quality if live.jpeg_quality is not None else default_quality
    data = codecs.encode_image(rgb, "jpeg", quality)
    return fm.CompressedImage(timestamp=stamp(t), frame_id=FRAME_CAMERA, data=data, format="jpeg")


__all__ = ["PREVIEW_JPEG_QUALITY", "PREVIEW_MAX_WIDTH", "ROUTE_RGBA", "LiveRated", "TypedChannel", "calibration_msg",
           "depth_msg", "json_channel", "live_image_msg", "location_fix_msg", "pose_channel", "preview_msg", "route_msg", "standard_channels"]  # fmt: skip
