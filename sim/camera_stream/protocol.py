"""The camera stream's wire format: how frames with truth depth and pose are encoded into messages and back.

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
"""

from __future__ import annotations

import json
import struct
import zlib
from urllib.parse import urlparse

import numpy as np

from flights.common.errors import UserError
from flights.common.frames import CameraMount
from flights.common.types import Frame, Intrinsics

MAGIC = b"UAVC"
VERSION = 1
HELLO, FRAME, BYE = 1, 2, 3
PREFIX = struct.Struct("<4sBBIQ")
DEFAULT_PORT = 5601
MAX_HEADER = 1 << 20
MAX_PAYLOAD = 1 << 30


class CameraStreamError(UserError):
    """The camera stream cannot be reached, broke, or sent something we cannot read."""


class CameraStreamClosed(CameraStreamError):
    """The server said goodbye: the simulation stopped streaming."""


def parse_stream_url(url: str) -> tuple[str, int]:
    """``tcp://HOST[:PORT]`` -> (host, port); the port defaults to :data:`DEFAULT_PORT`."""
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


def encode_message(kind: int, header: dict, payload: bytes = b"") -> bytes:
    h = json.dumps(header, separators=(",", ":")).encode()
    return PREFIX.pack(MAGIC, VERSION, kind, len(h), len(payload)) + h + payload


def decode_prefix(data: bytes, source: str) -> tuple[int, int, int]:
    """The first :data:`PREFIX` bytes of a message -> (kind, header length, payload length), checked."""
    magic, version, kind, hlen, plen = PREFIX.unpack(data)
    if magic != MAGIC:
        raise CameraStreamError(f"camera stream {source}: not a uavdepth camera stream (bad magic {magic!r})")
    if version != VERSION:
        raise CameraStreamError(
            f"camera stream {source}: protocol version {version}, this client speaks {VERSION}; update uavdepth on both sides"
        )
    if hlen > MAX_HEADER or plen > MAX_PAYLOAD:
        raise CameraStreamError(f"camera stream {source}: message too large ({hlen} + {plen} bytes)")
    return kind, hlen, plen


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
