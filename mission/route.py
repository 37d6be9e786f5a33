"""The route model: home plus an ordered list of mission items, and what can be measured on it.

A :class:`Route` holds only the one-MAVLink-command items of
:mod:`mission.spec` (planners are expanded by :mod:`mission.plan`) with every
position resolved to lat/lon, plus the geofence, rally points and the limits
validation checks against; one that holds a NaN, an infinity or a
coordinate out of range cannot be made (:mod:`mission.route_checks`).
Altitudes stay as written: metres above home (``alt_mode: relative``) or AMSL.

Normalisations make every route have exactly one MAVLink form (so file
round trips are lossless): ``north``/``east`` positions become lat/lon, a
``speed`` item right after a waypoint without a speed becomes that waypoint's
speed (the same DO_CHANGE_SPEED on the wire), and a take-off positioned at
home (within 1.5e-7 degrees, MAVLink's resolution) has no position of its own.

The flown path (:meth:`Route.path`) is what the vehicle is expected to
follow: from home up to the take-off altitude, straight legs between
positions, landings straight down.  Ground is taken to be flat at home's
altitude (there is no terrain model), so "AGL" means "above home".
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from flights.common.frames import GeoPoint, enu_to_geodetic, geodetic_to_enu, geodetic_to_ned
from mission.route_checks import RouteError, check_route
from mission.spec import (
    ITEM_TYPES,
    MAX_ROUTE_ITEMS,
    CameraItem,
    Geofence,
    LandItem,
    LoiterItem,
    MavlinkItem,
    RallyPoint,
    RtlItem,
    SpeedItem,
    TakeoffItem,
    WaypointItem,
)

RouteItem = TakeoffItem | WaypointItem | LoiterItem | SpeedItem | CameraItem | LandItem | RtlItem | MavlinkItem

# A loiter with "default" radius (0) is costed at this radius for length and duration.
DEFAULT_LOITER_RADIUS_M = 10.0
# A waypoint's acceptance radius 0 means the autopilot's default (PX4 NAV_ACC_RAD).
DEFAULT_ACCEPTANCE_RADIUS_M = 2.0
# Landing as PX4 does it (its defaults): the descent slows from descent_rate at LAND_ALT1
# to LAND_SPEED at LAND_ALT2 and stays there to the ground.
LAND_SPEED, LAND_ALT1, LAND_ALT2 = 0.7, 10.0, 5.0


class BBox(NamedTuple):
    """Geographic bounding box in degrees."""

    min_lat: float
    min_lon: float
    max_lat: float
    max_lon: float


@dataclass(frozen=True)
class PlannedArea:
    """What a planner of the spec covered, kept for pictures: the route's items alone have lost it.

    ``points`` (lat, lon): a survey's polygon, a corridor's centre line, an orbit's centre; ``size`` metres: the
    corridor's width, the orbit's radius.
    """

    kind: str  # "survey" | "corridor" | "orbit"
    index: int  # the spec's route entry that planned it
    points: tuple[tuple[float, float], ...]
    size: float = 0.0


class Vertex(NamedTuple):
    """One corner of the flown path: local NED metres at home, and the item that put it there (-1 = home)."""

    ned: tuple[float, float, float]
    index: int
    stop: bool  # the vehicle comes to rest here (hold, loiter, take-off, landing)


@dataclass(frozen=True)
class Route:
    """What to fly: home, items (all with lat/lon), fence, rally points and the limits to check."""

    home: GeoPoint
    items: tuple[RouteItem, ...] = ()
    geofence: Geofence = Geofence()
    rally: tuple[RallyPoint, ...] = ()
    cruise_speed: float = 8.0
    max_speed: float = 15.0
    min_alt: float = 2.0
    endurance: float | None = None
    reserve: float = 0.2
    accel: float = 2.0
    climb_rate: float = 3.0
    descent_rate: float = 1.5
    name: str = field(default="", compare=False)
    # the spec's planners (survey polygons, corridors, orbits) for pictures; not flown, not in any file format
    areas: tuple[PlannedArea, ...] = field(default=(), compare=False)

    def __post_init__(self) -> None:
        if len(self.items) > MAX_ROUTE_ITEMS:  # before normalising a million items
            raise RouteError(f"{len(self.items)} items; a route may have at most {MAX_ROUTE_ITEMS}")
        for item in self.items:
            if not isinstance(item, ITEM_TYPES):
                raise TypeError(f"{type(item).__name__} is not a route item; expand planners with mission.plan")
        object.__setattr__(self, "items", tuple(_normalise(self.home, self.items)))
        object.__setattr__(self, "rally", tuple(_resolve(self.home, r) for r in self.rally))
        check_route(self)  # NaN, inf or lat 91 anywhere: a RouteError, so no such route ever exists

    # -- positions ---------------------------------------------------------

    def alt_relative(self, item) -> float:
        """The item's altitude in metres above home."""
        return item.alt - self.home.alt if getattr(item, "alt_mode", "relative") == "amsl" else item.alt

    def point(self, item) -> GeoPoint | None:
        """Where a positioned item is, with AMSL altitude; ``None`` for items without a position."""
        if isinstance(item, (WaypointItem, LoiterItem)):
            return GeoPoint(item.lat, item.lon, self.home.alt + self.alt_relative(item))
        if isinstance(item, LandItem) and item.lat is not None:
            return GeoPoint(item.lat, item.lon, self.home.alt)
        return None

    def ned(self, item) -> np.ndarray | None:
        """Local NED metres at home of a positioned item (``None`` otherwise)."""
        p = self.point(item)
        return None if p is None else geodetic_to_ned(p.lat, p.lon, p.alt, self.home)

    def east_north(self, lat, lon) -> np.ndarray:
        """(east, north) metres at home of latitudes/longitudes (scalars or arrays: shape (..., 2))."""
        enu = geodetic_to_enu(np.asarray(lat, dtype=float), np.asarray(lon, dtype=float), self.home.alt, self.home)
        return enu[..., :2]

    def enu(self) -> np.ndarray:
        """ENU metres at home of every positioned item, in order (N x 3)."""
        pts = [self.ned(i) for i in self.items]
        arr = np.array([p for p in pts if p is not None]).reshape(-1, 3)
        return arr[:, [1, 0, 2]] * np.array([1.0, 1.0, -1.0])

    def bbox(self) -> BBox:
        """Bounding box of home, every positioned item, fence and rally point."""
        lats, lons = [self.home.lat], [self.home.lon]
        for item in self.items:
            p = self.point(item)
            if p is not None:
                lats.append(p.lat)
                lons.append(p.lon)
        for poly in self.geofence.polygons:
            lats += [p[0] for p in poly.points]
            lons += [p[1] for p in poly.points]
        for r in self.rally:
            lats.append(r.lat)
            lons.append(r.lon)
        for c in self.geofence.circles:
            ring = enu_to_geodetic(
                np.array([0.0, c.radius, 0.0, -c.radius]),
                np.array([c.radius, 0.0, -c.radius, 0.0]),
                0.0,
                GeoPoint(c.lat, c.lon),
            )
            lats += list(ring[:, 0])
            lons += list(ring[:, 1])
        return BBox(min(lats), min(lons), max(lats), max(lons))

    def max_alt(self) -> float:
        """Highest planned altitude above home."""
        alts = [0.0]
        for item in self.items:
            if isinstance(item, TakeoffItem):
                alts.append(item.alt)
            elif isinstance(item, (WaypointItem, LoiterItem)):
                alts.append(self.alt_relative(item))
        return max(alts)

    # -- the flown path ----------------------------------------------------

    def path(self) -> list[Vertex]:
        """The path the vehicle is expected to fly, from home on the ground to the end."""
        here = np.zeros(3)
        out = [Vertex((0.0, 0.0, 0.0), -1, True)]

        def go(p, index, stop):
            nonlocal here
            here = np.asarray(p, dtype=float)
            out.append(Vertex(tuple(float(v) for v in here), index, stop))

        for i, item in enumerate(self.items):
            if isinstance(item, TakeoffItem):
                go((here[0], here[1], -item.alt), i, True)
            elif isinstance(item, (WaypointItem, LoiterItem)):
                stop = isinstance(item, LoiterItem) or item.hold > 0
                go(self.ned(item), i, stop)
            elif isinstance(item, LandItem):
                if item.lat is not None:
                    p = self.ned(item)
                    go((p[0], p[1], here[2]), i, False)
                go((here[0], here[1], 0.0), i, True)
            elif isinstance(item, RtlItem):
                go((0.0, 0.0, here[2]), i, False)
                go((0.0, 0.0, 0.0), i, True)
        return out

    def path_ned(self) -> np.ndarray:
        """The flown path's corners as an (N, 3) array of NED metres at home."""
        return np.array([v.ned for v in self.path()], dtype=float).reshape(-1, 3)

    def distance_to_path(self, points_ned, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Each point's 3-D distance (m) to the flown path (its legs ``start`` to ``stop``): the cross-track error."""
        path = self.path_ned()[start : None if stop is None else stop + 1]
        pts = np.asarray(points_ned, dtype=float).reshape(-1, 3)
        if len(path) == 1:
            return np.linalg.norm(pts - path[0], axis=1)
        a, b = path[:-1], path[1:]
        ab = b - a
        den = np.maximum((ab * ab).sum(axis=1), 1e-12)
        # Projection of every point onto every leg, clamped to the leg: (points, legs)
        t = np.clip(((pts[:, None, :] - a[None]) * ab[None]).sum(axis=2) / den[None], 0.0, 1.0)
        nearest = a[None] + t[..., None] * ab[None]
        return np.linalg.norm(pts[:, None, :] - nearest, axis=2).min(axis=1)

    def length_m(self) -> float:
        """3-D length of the flown path plus the circles flown by loiter-turns items."""
        p = self.path_ned()
        total = float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0
        for item in self.items:
            if isinstance(item, LoiterItem) and item.turns:
                total += 2 * math.pi * (item.radius or DEFAULT_LOITER_RADIUS_M) * item.turns
        return total

    def duration_s(self) -> float:
        """Estimated flight time: trapezoidal speed profiles on each leg (``accel``), slowing for
        corners to what an arc inside the acceptance radius allows, climbs and descents at
        ``climb_rate``/``descent_rate`` (landings as PX4 lands), plus hold and loiter times."""
        verts = self.path()
        speeds = self._leg_speeds(verts)
        total = 0.0
        pts = [np.asarray(v.ned) for v in verts]
        # Speed at each corner: 0 where the vehicle stops, else limited by the turn.
        corner = [0.0] * len(verts)
        for k in range(1, len(verts) - 1):
            if verts[k].stop:
                continue
            a, b = pts[k] - pts[k - 1], pts[k + 1] - pts[k]
            na, nb = np.linalg.norm(a), np.linalg.norm(b)
            if na < 1e-6 or nb < 1e-6:
                continue
            turn = math.acos(max(-1.0, min(1.0, float(np.dot(a, b) / (na * nb)))))
            corner[k] = min(speeds[k - 1], speeds[k], self._corner_speed(verts[k].index, turn))
        for k in range(1, len(verts)):
            d = pts[k] - pts[k - 1]
            horiz, vert = float(np.hypot(d[0], d[1])), float(d[2])
            if horiz < 1e-6:
                if vert < 0:
                    total += -vert / self.climb_rate
                elif pts[k][2] == 0.0:  # a landing
                    total += _landing_time(-pts[k - 1][2], self.descent_rate)
                else:
                    total += vert / self.descent_rate
                continue
            total += _trapezoid_time(float(np.linalg.norm(d)), corner[k - 1], corner[k], speeds[k - 1], self.accel)
        for item in self.items:
            if isinstance(item, WaypointItem):
                total += item.hold
            elif isinstance(item, LoiterItem):
                if item.time is not None:
                    total += item.time
                else:
                    r = item.radius or DEFAULT_LOITER_RADIUS_M
                    total += 2 * math.pi * r * item.turns / self.cruise_speed
        return total

    def _corner_speed(self, index: int, turn: float) -> float:
        """Fastest speed through a corner turning ``turn`` rad: an arc tangent to both legs inside the
        waypoint's acceptance radius r (radius r / tan(turn / 2)) flown at ``accel`` sideways."""
        if turn < 1e-6:
            return math.inf
        item = self.items[index] if 0 <= index < len(self.items) else None
        r = getattr(item, "acceptance_radius", 0.0) or DEFAULT_ACCEPTANCE_RADIUS_M
        return math.sqrt(self.accel * r / max(math.tan(turn / 2), 1e-9)) if turn < math.pi - 1e-6 else 0.0

    def _leg_speeds(self, verts: list[Vertex]) -> list[float]:
        """The commanded speed on each leg (leg k runs from vertex k to k+1)."""
        speed_after: dict[int, float] = {}
        speed = self.cruise_speed
        for i, item in enumerate(self.items):
            if isinstance(item, SpeedItem):
                speed = item.speed
            elif isinstance(item, WaypointItem) and item.speed is not None:
                speed = item.speed
            speed_after[i] = speed
        out = []
        for v in verts[:-1]:
            out.append(min(speed_after.get(v.index, self.cruise_speed), self.max_speed))
        return out or [self.cruise_speed]


def _landing_time(height: float, descent_rate: float) -> float:
    """Seconds to land from ``height`` m: descent_rate above LAND_ALT1, LAND_SPEED below LAND_ALT2, linear between."""
    if descent_rate <= LAND_SPEED:
        return height / descent_rate
    t = max(height - LAND_ALT1, 0.0) / descent_rate
    top, bottom = min(height, LAND_ALT1), min(height, LAND_ALT2)
    if top > bottom:  # v(z) linear in z between the two heights: integrate dz / v
        slope = (descent_rate - LAND_SPEED) / (LAND_ALT1 - LAND_ALT2)
        v_top = LAND_SPEED + slope * (top - LAND_ALT2)
        v_bottom = LAND_SPEED + slope * (bottom - LAND_ALT2)
        t += math.log(v_top / v_bottom) / slope
    return t + bottom / LAND_SPEED


def _trapezoid_time(length: float, v_in: float, v_out: float, v_max: float, a: float) -> float:
    """Time to cover ``length`` starting at ``v_in`` and ending at ``v_out`` with cruise ``v_max``."""
    v_in, v_out = min(v_in, v_max), min(v_out, v_max)
    d_acc = (v_max**2 - v_in**2) / (2 * a)
    d_dec = (v_max**2 - v_out**2) / (2 * a)
    if d_acc + d_dec <= length:
        return (v_max - v_in) / a + (v_max - v_out) / a + (length - d_acc - d_dec) / v_max
    v_peak = math.sqrt(max((2 * a * length + v_in**2 + v_out**2) / 2, 0.0))
    v_peak = max(v_peak, v_in, v_out, 1e-6)
    return max((v_peak - v_in) / a + (v_peak - v_out) / a, length / v_peak)


def _latlon(home: GeoPoint, north: float, east: float) -> tuple[float, float]:
    lat, lon, _ = enu_to_geodetic(east, north, 0.0, home)
    return float(lat), float(lon)


def _resolve(home: GeoPoint, item):
    """Replace north/east metres of home (item and point of interest) by lat/lon."""
    changes = {}
    if getattr(item, "north", None) is not None:
        changes["lat"], changes["lon"] = _latlon(home, item.north, item.east)
        changes["north"] = changes["east"] = None
    if getattr(item, "poi_north", None) is not None:
        changes["poi_lat"], changes["poi_lon"] = _latlon(home, item.poi_north, item.poi_east)
        changes["poi_north"] = changes["poi_east"] = None
    return dataclasses.replace(item, **changes) if changes else item


def _normalise(home: GeoPoint, items) -> list:
    out: list = []
    for item in items:
        item = _resolve(home, item)
        if isinstance(item, TakeoffItem) and item.lat is not None:
            if abs(item.lat - home.lat) < 1.5e-7 and abs(item.lon - home.lon) < 1.5e-7:
                item = dataclasses.replace(item, lat=None, lon=None)  # "at home" has one form
        prev = out[-1] if out else None
        if isinstance(item, SpeedItem) and isinstance(prev, WaypointItem) and prev.speed is None:
            out[-1] = dataclasses.replace(prev, speed=item.speed)
            continue
        out.append(item)
    return out
