"""The record's vocabulary: topic names, coordinate frame ids, JSON schemas, and Foxglove message pieces.

Writer and reader agree on these names; the table of topics and their schemas
is in :mod:`flights.record`'s docstring.  Foxglove is imported inside the
builders, not here, so naming a topic costs no foxglove import.
"""

from __future__ import annotations

from flights.common import frames

TOPIC_IMAGE = "/camera/image"
TOPIC_CALIBRATION = "/camera/calibration"
TOPIC_TF = "/tf"
TOPIC_POSE = "/pose"
TOPIC_GPS = "/gps"
TOPIC_TELEMETRY = "/telemetry"
TOPIC_TRUTH_DEPTH = "/truth/depth"
TOPIC_TRUTH_POSE = "/truth/pose"
TOPIC_EVENTS = "/mission/events"
TOPIC_ROUTE = "/mission/route"  # the planned path as a foxglove.SceneUpdate in the world frame (the 3D panel)
DEPTH_PREFIX = "/depth/"
PREVIEW_SUFFIX = "/preview"  # a depth channel's colourised JPEG, a few per second, for eyes (Foxglove)
DEPTH_PREVIEW_HZ = 2.0  # how often by default (flight time): ~1 % of a record's bytes

FRAME_MAP = "map"  # local ENU at home, z up: the frame Foxglove's 3D panel should display (map -> world is static)
FRAME_WORLD = "world"  # local NED at home
FRAME_BODY = "base_link"  # body FRD
FRAME_CAMERA = "camera"  # optical: x right, y down, z forward


def depth_topic(model: str) -> str:
    return f"{DEPTH_PREFIX}{model}"


def stats_topic(model: str) -> str:
    return f"{DEPTH_PREFIX}{model}/stats"


def preview_topic(depth_channel: str) -> str:
    """``/depth/rtsmono-xs`` -> ``/depth/rtsmono-xs/preview`` (also ``/truth/depth`` -> ``/truth/depth/preview``)."""
    return f"{depth_channel}{PREVIEW_SUFFIX}"


def model_of_topic(topic: str) -> str | None:
    """``/depth/rtsmono-xs`` -> ``rtsmono-xs``; None for stats, previews or other topics."""
    if topic.startswith(DEPTH_PREFIX) and not topic.endswith(("/stats", PREVIEW_SUFFIX)):
        return topic[len(DEPTH_PREFIX) :]
    return None


# The JSON Schema of each JSON channel, by the key the writer names it with.
JSON_SCHEMAS: dict[str, dict] = {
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


def stamp(t_ns: int):
    """Flight-clock ns -> foxglove ``Timestamp``."""
    from foxglove.messages import Timestamp

    t_ns = int(t_ns)
    return Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)


def vec_quat(position, q_wxyz):
    """Position and quaternion (w, x, y, z) -> foxglove ``Vector3`` and ``Quaternion`` (x, y, z, w)."""
    from foxglove.messages import Quaternion, Vector3

    x, y, z = (float(v) for v in position)
    qx, qy, qz, qw = (float(v) for v in frames.quat_to_xyzw(q_wxyz))
    return Vector3(x=x, y=y, z=z), Quaternion(x=qx, y=qy, z=qz, w=qw)


def pose_msg(position, q_wxyz):
    """Position and quaternion (w, x, y, z) -> foxglove ``Pose``."""
    from foxglove.messages import Pose

    v, q = vec_quat(position, q_wxyz)
    return Pose(position=v, orientation=q)


__all__ = [
    "DEPTH_PREFIX",
    "DEPTH_PREVIEW_HZ",
    "FRAME_BODY",
    "FRAME_CAMERA",
    "FRAME_MAP",
    "FRAME_WORLD",
    "JSON_SCHEMAS",
    "TOPIC_CALIBRATION",
    "TOPIC_EVENTS",
    "TOPIC_ROUTE",
    "TOPIC_GPS",
    "TOPIC_IMAGE",
    "TOPIC_POSE",
    "TOPIC_TELEMETRY",
    "TOPIC_TF",
    "TOPIC_TRUTH_DEPTH",
    "TOPIC_TRUTH_POSE",
    "depth_topic",
    "model_of_topic",
    "preview_topic",
    "PREVIEW_SUFFIX",
    "pose_msg",
    "stamp",
    "stats_topic",
    "vec_quat",
]
