"""The sim camera on the wire: a loopback TCP stream of frames with truth depth and pose, and its client.

``uavdepth sim --camera`` serves it (see :func:`attach_camera`); the
companion side reads it with :class:`CameraStreamClient` as ``Frame`` objects,
the same type a real OpenCV camera yields.

* :mod:`sim.camera_stream.protocol`: the wire format (messages, encoding, errors, URLs);
* :mod:`sim.camera_stream.server`: the server, and the render loop that feeds it from the simulator;
* :mod:`sim.camera_stream.client`: the client.

The command-line options (``--camera``, ``--camera-port``, ...) are in :mod:`sim.cli`.
"""

from sim.camera_stream.client import CameraStreamClient
from sim.camera_stream.protocol import (
    BYE,
    DEFAULT_PORT,
    FRAME,
    HELLO,
    VERSION,
    CameraStreamClosed,
    CameraStreamError,
    decode_frame,
    encode_frame,
    encode_message,
    parse_stream_url,
)
from sim.camera_stream.server import MAX_CLIENTS, CameraAttachment, CameraStreamServer, attach_camera

__all__ = [
    "BYE",
    "DEFAULT_PORT",
    "FRAME",
    "HELLO",
    "MAX_CLIENTS",
    "VERSION",
    "CameraAttachment",
    "CameraStreamClient",
    "CameraStreamClosed",
    "CameraStreamError",
    "CameraStreamServer",
    "attach_camera",
    "decode_frame",
    "encode_frame",
    "encode_message",
    "parse_stream_url",
]
