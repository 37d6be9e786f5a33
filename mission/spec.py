"""The ``mission:`` section of a flight spec: home, route items or a planner, geofence, limits.

These are the typed, immutable objects the YAML is validated into (see
:mod:`flights.common.config`).  Altitudes are metres relative to home unless
an item says ``alt_mode: amsl``; angles in YAML are degrees, as in QGC.
A route item gives its position either as ``lat``/``lon`` or as metres
``north``/``east`` of home.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Literal, Union

from flights.common.frames import GeoPoint

AltMode = Literal["relative", "amsl"]


@dataclass(frozen=True)
class Home:
    lat: float = field(metadata={"range": (-90, 90)})
    lon: float = field(metadata={"range": (-180, 180)})
    alt: float = 0.0  # AMSL metres of the take-off point

    def geo(self) -> GeoPoint:
        return GeoPoint(self.lat, self.lon, self.alt)


@dataclass(frozen=True)
class _Positioned:
    """Shared by items that have a position: lat/lon, or north/east metres of home."""

    lat: float | None = field(default=None, metadata={"range": (-90, 90)})
    lon: float | None = field(default=None, metadata={"range": (-180, 180)})
    north: float | None = None
    east: float | None = None
    alt: float = field(default=30.0, metadata={"range": (-500, 10000)})
    alt_mode: AltMode = "relative"

    def __post_init__(self) -> None:
        geo = self.lat is not None or self.lon is not None
        local = self.north is not None or self.east is not None
        if geo and local:
            raise ValueError("give either lat/lon or north/east, not both")
        if geo and (self.lat is None or self.lon is None):
            raise ValueError("lat and lon must be given together")
        if local and (self.north is None or self.east is None):
            raise ValueError("north and east must be given together")
        if not geo and not local:
            raise ValueError("a position is needed: lat/lon or north/east")


@dataclass(frozen=True)
class TakeoffItem:
    TYPE: ClassVar[str] = "takeoff"
    alt: float = field(default=30.0, metadata={"range": (1, 1000)})


@dataclass(frozen=True)
class WaypointItem(_Positioned):
    TYPE: ClassVar[str] = "waypoint"
    speed: float | None = field(default=None, metadata={"range": (0.1, 40)})
    acceptance_radius: float = field(default=2.0, metadata={"range": (0.1, 100)})
    hold: float = field(default=0.0, metadata={"range": (0, 3600)})
    yaw_mode: Literal["next", "fixed", "poi"] = "next"
    heading_deg: float | None = None  # with yaw_mode: fixed
    poi_north: float | None = None  # with yaw_mode: poi
    poi_east: float | None = None


@dataclass(frozen=True)
class LoiterItem(_Positioned):
    TYPE: ClassVar[str] = "loiter"
    time: float = field(default=10.0, metadata={"range": (0, 36000)})


@dataclass(frozen=True)
class SpeedItem:
    TYPE: ClassVar[str] = "speed"
    speed: float = field(metadata={"range": (0.1, 40)})


@dataclass(frozen=True)
class LandItem:
    TYPE: ClassVar[str] = "land"


@dataclass(frozen=True)
class RtlItem:
    TYPE: ClassVar[str] = "rtl"


RouteItemSpec = Union[TakeoffItem, WaypointItem, LoiterItem, SpeedItem, LandItem, RtlItem]


@dataclass(frozen=True)
class FencePolygon:
    points: tuple[tuple[float, float], ...] = field(metadata={"min_len": 3})  # (lat, lon) pairs
    inclusion: bool = True


@dataclass(frozen=True)
class FenceCircle:
    lat: float
    lon: float
    radius: float = field(metadata={"range": (0.1, 1e6)})
    inclusion: bool = True


@dataclass(frozen=True)
class Geofence:
    polygons: tuple[FencePolygon, ...] = ()
    circles: tuple[FenceCircle, ...] = ()
    max_alt: float | None = field(default=120.0, metadata={"range": (1, 10000)})  # AGL metres
    max_distance: float | None = field(default=None, metadata={"range": (1, 1e6)})  # metres from home


@dataclass(frozen=True)
class MissionSpec:
    home: Home
    route: tuple[RouteItemSpec, ...] = field(default=(), metadata={"min_len": 0})
    cruise_speed: float = field(default=8.0, metadata={"range": (0.5, 40)})
    max_speed: float = field(default=15.0, metadata={"range": (0.5, 40)})
    geofence: Geofence = Geofence()
