"""What every uavdepth package shares: frames and geodesy, the flight clock, config loading, errors, JSON values, WxH sizes, depth colours, lazy APIs, the CPU's name.

This sub-package is the one place ``mission``, ``perception`` and ``sim`` may
import from ``flights``; it imports nothing else of uavdepth.
"""

from flights.common import frames
from flights.common.clock import monotonic_ns, ns_to_s, s_to_ns
from flights.common.config import ConfigError, build, load_yaml, parse_yaml, to_plain
from flights.common.errors import UserError
from flights.common.frames import CameraMount, GeoPoint
from flights.common.jsonable import jsonable
from flights.common.machine import cpu_model
from flights.common.sizes import parse_wxh
from flights.common.types import Frame, Intrinsics

__all__ = [
    "CameraMount",
    "ConfigError",
    "Frame",
    "GeoPoint",
    "Intrinsics",
    "UserError",
    "build",
    "cpu_model",
    "frames",
    "jsonable",
    "load_yaml",
    "monotonic_ns",
    "ns_to_s",
    "parse_wxh",
    "parse_yaml",
    "s_to_ns",
    "to_plain",
]
