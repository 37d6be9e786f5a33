"""The ``mission:`` section of a flight spec: home, route items and planners, geofence, limits, rally points.

These are the typed, immutable objects the YAML is validated into (see
:mod:`flights.common.config`).  Altitudes are metres relative to home unless
an item says ``alt_mode: amsl``; angles in YAML are degrees, as in QGC.
A route item gives its position either as ``lat``/``lon`` or as metres
``north``/``east`` of home.

Two kinds of route entries:

* **items** — one MAVLink mission item each (``takeoff``, ``waypoint``,
  ``loiter``, ``speed``, ``camera``, ``land``, ``rtl``, and ``mavlink`` for any
  other raw command).  A planned :class:`mission.Route` holds only these, with
  positions resolved to lat/lon, so the same classes are also our YAML route
  file format.
* **planners** — ``survey``, ``orbit`` and ``corridor``, expanded into items by
  :mod:`mission.plan`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Literal, Union

from flights.common.frames import GeoPoint

AltMode = Literal["relative", "amsl"]

# The most items a route (or a spec's route list) may have.  MAVLink counts mission items in a uint16
# and a route item is at most 3 of them (ROI, waypoint, speed), so 10,000 always fits the protocol;
# real autopilots hold far fewer (PX4 stores 500 on flight-controller boards, 65,534 in SITL).
MAX_ROUTE_ITEMS = 10_000
# (lat, lon) pairs: each is range-checked where it is written.
LATLON = {"pairs_range": ((-90, 90), (-180, 180))}
# Metres north/east of home: beyond 1000 km a local frame means nothing (1e9 m wraps round the Earth to
# some valid-looking latitude), and no geofence reaches further.
LOCAL = {"range": (-1e6, 1e6)}
LOCAL_PAIRS = {"pairs_range": ((-1e6, 1e6), (-1e6, 1e6))}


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
    north: float | None = field(default=None, metadata=LOCAL)
    east: float | None = field(default=None, metadata=LOCAL)
    alt: float = field(default=30.0, metadata={"range": (-500, 10000)})
    alt_mode: AltMode = "relative"

    def __post_init__(self) -> None:
        _check_position(self, required=True)


def _check_position(item, required: bool) -> None:
    geo = item.lat is not None or item.lon is not None
    local = item.north is not None or item.east is not None
    if geo and local:
        raise ValueError("give either lat/lon or north/east, not both")
    if geo and (item.lat is None or item.lon is None):
        raise ValueError("lat and lon must be given together")
    if local and (item.north is None or item.east is None):
        raise ValueError("north and east must be given together")
    if required and not geo and not local:
        raise ValueError("a position is needed: lat/lon or north/east")


@dataclass(frozen=True)
class TakeoffItem:
    """Climb vertically to ``alt`` metres above home (MAV_CMD_NAV_TAKEOFF).

    ``lat``/``lon`` are the take-off position QGC may store; by default the
    item carries home's.  (A multicopter climbs where it stands either way.)
    """

    TYPE: ClassVar[str] = "takeoff"
    alt: float = field(default=30.0, metadata={"range": (1, 1000)})
    lat: float | None = field(default=None, metadata={"range": (-90, 90)})
    lon: float | None = field(default=None, metadata={"range": (-180, 180)})

    def __post_init__(self) -> None:
        if (self.lat is None) != (self.lon is None):
            raise ValueError("lat and lon must be given together")


@dataclass(frozen=True)
class WaypointItem(_Positioned):
    """Fly to a point (MAV_CMD_NAV_WAYPOINT).

    ``speed`` is the speed from this waypoint on (as QGC and MAVSDK do it: a
    DO_CHANGE_SPEED right after the waypoint).  ``yaw_mode``: ``next`` faces
    the next waypoint, ``fixed`` holds ``heading_deg`` (clockwise from north),
    ``poi`` faces a point of interest (``poi_lat``/``poi_lon`` or
    ``poi_north``/``poi_east``, at ``poi_alt`` metres above home) through
    DO_SET_ROI_LOCATION.
    """

    TYPE: ClassVar[str] = "waypoint"
    speed: float | None = field(default=None, metadata={"range": (0.1, 40)})
    acceptance_radius: float = field(default=2.0, metadata={"range": (0, 100)})  # 0: the autopilot's default
    hold: float = field(default=0.0, metadata={"range": (0, 3600)})
    yaw_mode: Literal["next", "fixed", "poi"] = "next"
    heading_deg: float | None = field(default=None, metadata={"range": (-360, 360)})  # with yaw_mode: fixed
    poi_north: float | None = field(default=None, metadata=LOCAL)  # with yaw_mode: poi
    poi_east: float | None = field(default=None, metadata=LOCAL)
    poi_lat: float | None = field(default=None, metadata={"range": (-90, 90)})
    poi_lon: float | None = field(default=None, metadata={"range": (-180, 180)})
    poi_alt: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.yaw_mode == "fixed" and self.heading_deg is None:
            raise ValueError("yaw_mode: fixed needs heading_deg")
        if self.yaw_mode != "fixed" and self.heading_deg is not None:
            raise ValueError("heading_deg is only used with yaw_mode: fixed")
        has_poi = any(v is not None for v in (self.poi_north, self.poi_east, self.poi_lat, self.poi_lon))
        if self.yaw_mode == "poi":
            if (self.poi_lat is None) == (self.poi_north is None):
                raise ValueError("yaw_mode: poi needs poi_lat/poi_lon or poi_north/poi_east")
            if (self.poi_lat is None) != (self.poi_lon is None) or (self.poi_north is None) != (self.poi_east is None):
                raise ValueError("poi_lat/poi_lon (or poi_north/poi_east) must be given together")
        elif has_poi:
            raise ValueError("poi_* keys are only used with yaw_mode: poi")


@dataclass(frozen=True)
class LoiterItem(_Positioned):
    """Loiter at a point for ``time`` seconds (NAV_LOITER_TIME) or ``turns`` circles (NAV_LOITER_TURNS).

    ``radius`` 0 means the vehicle's default; ``clockwise`` picks the direction.
    With neither ``time`` nor ``turns`` it loiters 10 s.
    """

    TYPE: ClassVar[str] = "loiter"
    time: float | None = field(default=None, metadata={"range": (0, 36000)})
    turns: float | None = field(default=None, metadata={"range": (0, 1000)})
    radius: float = field(default=0.0, metadata={"range": (0, 10000)})
    clockwise: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.time is not None and self.turns is not None:
            raise ValueError("give either time or turns, not both")
        if self.time is None and self.turns is None:
            object.__setattr__(self, "time", 10.0)


@dataclass(frozen=True)
class SpeedItem:
    """Change the ground speed from here on (MAV_CMD_DO_CHANGE_SPEED)."""

    TYPE: ClassVar[str] = "speed"
    speed: float = field(metadata={"range": (0.1, 40)})


@dataclass(frozen=True)
class CameraItem:
    """Camera triggering: every ``value`` metres (``distance``, DO_SET_CAM_TRIGG_DIST) or seconds
    (``interval``, IMAGE_START_CAPTURE); ``value: 0`` stops it."""

    TYPE: ClassVar[str] = "camera"
    mode: Literal["distance", "interval"] = "distance"
    value: float = field(default=0.0, metadata={"range": (0, 1e5)})


@dataclass(frozen=True)
class LandItem:
    """Land at a point, or where the vehicle is when no position is given (MAV_CMD_NAV_LAND)."""

    TYPE: ClassVar[str] = "land"
    lat: float | None = field(default=None, metadata={"range": (-90, 90)})
    lon: float | None = field(default=None, metadata={"range": (-180, 180)})
    north: float | None = field(default=None, metadata=LOCAL)
    east: float | None = field(default=None, metadata=LOCAL)

    def __post_init__(self) -> None:
        _check_position(self, required=False)


@dataclass(frozen=True)
class RtlItem:
    """Return to launch (the autopilot's RTL: climb to its return altitude, fly home, land)."""

    TYPE: ClassVar[str] = "rtl"


@dataclass(frozen=True)
class MavlinkItem:
    """Any other MAVLink mission command, kept exactly as written (params ``null`` = NaN)."""

    TYPE: ClassVar[str] = "mavlink"
    command: int = field(metadata={"range": (0, 65535)})
    frame: int = field(default=2, metadata={"range": (0, 255)})
    params: tuple[float | None, float | None, float | None, float | None] = (None, None, None, None)
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    autocontinue: bool = True


# ---------------------------------------------------------------------------
# Planners: expanded into the items above by mission.plan
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class _CameraSweep:
    """What survey and corridor share: parallel passes of a nadir camera at ``alt``.

    The footprint is ``2 * alt * tan(fov/2)`` across (hfov) and along (vfov)
    track; overlaps set line spacing and trigger distance; ``turnaround``
    extends each pass; ``speed`` applies from the first pass on.
    """

    # None: the altitude the route is at when the sweep starts (the item before's, or the take-off's)
    alt: float | None = field(default=None, metadata={"range": (1, 10000)})
    alt_mode: AltMode = "relative"
    hfov_deg: float = field(default=70.0, metadata={"range": (1, 170)})
    vfov_deg: float = field(default=50.0, metadata={"range": (1, 170)})
    side_overlap: float = field(default=0.7, metadata={"range": (0, 0.95)})
    front_overlap: float = field(default=0.8, metadata={"range": (0, 0.95)})
    turnaround: float = field(default=10.0, metadata={"range": (0, 1000)})
    speed: float | None = field(default=None, metadata={"range": (0.1, 40)})
    trigger: bool = True


@dataclass(frozen=True)
class SurveyItem(_CameraSweep):
    """A lawnmower over a polygon, with line spacing from the camera footprint.

    The polygon is ``polygon`` ((lat, lon) pairs) or ``polygon_ne`` ((north,
    east) metres of home).  The nadir camera's ground footprint across track
    is ``2 * alt * tan(hfov/2)``; lines are ``footprint * (1 - side_overlap)``
    apart, and with ``trigger`` the camera fires every ``along-track
    footprint * (1 - front_overlap)`` metres on the lines.  ``angle_deg`` is
    the line direction (clockwise from north); ``turnaround`` extends each
    line beyond the polygon so the vehicle is straight and at speed over it;
    ``crosshatch`` flies a second pattern at ``angle_deg + 90``.  Lines are
    clipped to the polygon; the legs run on beyond it (turnaround, plus as far
    as the swath still needs photos where an edge is slanted to the lines).
    ``speed`` is flown from the first line on (it stays in force afterwards,
    as any DO_CHANGE_SPEED does).
    """

    TYPE: ClassVar[str] = "survey"
    polygon: tuple[tuple[float, float], ...] | None = field(default=None, metadata=LATLON)
    polygon_ne: tuple[tuple[float, float], ...] | None = field(default=None, metadata=LOCAL_PAIRS)
    angle_deg: float = field(default=0.0, metadata={"range": (-360, 360)})
    crosshatch: bool = False

    def __post_init__(self) -> None:
        if (self.polygon is None) == (self.polygon_ne is None):
            raise ValueError("give the area as either polygon (lat, lon pairs) or polygon_ne (north, east metres)")
        pts = self.polygon if self.polygon is not None else self.polygon_ne
        if len(pts) < 3:
            raise ValueError(f"a survey polygon needs at least 3 points, got {len(pts)}")


@dataclass(frozen=True)
class OrbitItem(_Positioned):
    """Circle a centre point ``laps`` times at ``radius`` metres, camera facing the centre.

    Flown as a polygon of waypoints whose chords stay within ``max_chord_error``
    metres of the circle (so a vehicle tracking the legs is within that of the
    circle too).  ``start_deg`` is the bearing from the centre to the entry point.
    """

    TYPE: ClassVar[str] = "orbit"
    # None: the altitude the route is at when the orbit starts (the item before's, or the take-off's)
    alt: float | None = field(default=None, metadata={"range": (-500, 10000)})
    radius: float = field(default=30.0, metadata={"range": (1, 10000)})
    laps: float = field(default=1.0, metadata={"range": (0.05, 100)})
    direction: Literal["cw", "ccw"] = "cw"
    start_deg: float = 0.0
    speed: float | None = field(default=None, metadata={"range": (0.1, 40)})
    face_centre: bool = True
    max_chord_error: float = field(default=0.5, metadata={"range": (0.01, 100)})


@dataclass(frozen=True)
class CorridorItem(_CameraSweep):
    """Passes along a polyline (``path`` lat/lon pairs or ``path_ne`` north/east metres).

    ``passes`` parallel lines cover ``width`` metres; without ``passes`` they
    are as many as the camera footprint needs with ``side_overlap``.  Passes
    alternate direction; ``turnaround`` extends each end.
    """

    TYPE: ClassVar[str] = "corridor"
    path: tuple[tuple[float, float], ...] | None = field(default=None, metadata=LATLON)
    path_ne: tuple[tuple[float, float], ...] | None = field(default=None, metadata=LOCAL_PAIRS)
    width: float = field(default=40.0, metadata={"range": (0, 10000)})
    passes: int | None = field(default=None, metadata={"range": (1, 100)})

    def __post_init__(self) -> None:
        if (self.path is None) == (self.path_ne is None):
            raise ValueError("give the corridor as either path (lat, lon pairs) or path_ne (north, east metres)")
        pts = self.path if self.path is not None else self.path_ne
        if len(pts) < 2:
            raise ValueError(f"a corridor path needs at least 2 points, got {len(pts)}")


RouteItemSpec = Union[
    TakeoffItem,
    WaypointItem,
    LoiterItem,
    SpeedItem,
    CameraItem,
    LandItem,
    RtlItem,
    MavlinkItem,
    SurveyItem,
    OrbitItem,
    CorridorItem,
]
# The item types a planned Route may hold (planners expand into these).
ITEM_TYPES = (TakeoffItem, WaypointItem, LoiterItem, SpeedItem, CameraItem, LandItem, RtlItem, MavlinkItem)
PLANNER_TYPES = (SurveyItem, OrbitItem, CorridorItem)


@dataclass(frozen=True)
class FencePolygon:
    points: tuple[tuple[float, float], ...] = field(metadata={"min_len": 3, **LATLON})  # (lat, lon) pairs
    inclusion: bool = True


@dataclass(frozen=True)
class FenceCircle:
    lat: float = field(metadata={"range": (-90, 90)})
    lon: float = field(metadata={"range": (-180, 180)})
    radius: float = field(metadata={"range": (0.1, 1e6)})
    inclusion: bool = True


@dataclass(frozen=True)
class Geofence:
    polygons: tuple[FencePolygon, ...] = ()
    circles: tuple[FenceCircle, ...] = ()
    max_alt: float | None = field(default=120.0, metadata={"range": (1, 10000)})  # AGL metres
    max_distance: float | None = field(default=None, metadata={"range": (1, 1e6)})  # metres from home


@dataclass(frozen=True)
class RallyPoint:
    """A safe landing point the autopilot may return to instead of home."""

    lat: float | None = field(default=None, metadata={"range": (-90, 90)})
    lon: float | None = field(default=None, metadata={"range": (-180, 180)})
    north: float | None = field(default=None, metadata=LOCAL)
    east: float | None = field(default=None, metadata=LOCAL)
    alt: float = field(default=30.0, metadata={"range": (-500, 10000)})  # metres above home

    def __post_init__(self) -> None:
        _check_position(self, required=True)


@dataclass(frozen=True)
class MissionSpec:
    """A mission.

    ``finish`` says how the vehicle comes home when the route does not already
    end in ``land`` or ``rtl``: ``rtl`` (the autopilot's return), ``land_home``
    (fly straight back to home at the last altitude, then land),
    ``land_here`` (land at the last point) or ``none`` (hover at the end).
    ``command_cruise`` puts a ``speed`` item with ``cruise_speed`` at the start
    of the route (after the take-off) unless the route sets a speed before its
    first leg, so the vehicle flies the speed the duration estimate assumes
    rather than its own default (PX4: MPC_XY_CRUISE).
    ``endurance`` (s) is the vehicle's flight time on a full battery; a route
    must fit in it with ``reserve`` (a fraction) to spare.  ``accel`` and
    ``climb_rate``/``descent_rate`` feed the duration estimate.
    """

    home: Home
    route: tuple[RouteItemSpec, ...] = field(default=(), metadata={"min_len": 0, "max_len": MAX_ROUTE_ITEMS})
    cruise_speed: float = field(default=8.0, metadata={"range": (0.5, 40)})
    max_speed: float = field(default=15.0, metadata={"range": (0.5, 40)})
    min_alt: float = field(default=2.0, metadata={"range": (-500, 10000)})  # metres above home, items in flight
    geofence: Geofence = Geofence()
    rally: tuple[RallyPoint, ...] = ()
    finish: Literal["none", "rtl", "land_home", "land_here"] = "none"
    command_cruise: bool = True
    endurance: float | None = field(default=None, metadata={"range": (1, 1e6)})
    reserve: float = field(default=0.2, metadata={"range": (0, 0.9)})
    accel: float = field(default=2.0, metadata={"range": (0.1, 20)})
    climb_rate: float = field(default=3.0, metadata={"range": (0.1, 20)})
    descent_rate: float = field(default=1.5, metadata={"range": (0.1, 20)})
