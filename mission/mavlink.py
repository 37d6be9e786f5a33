"""Route items <-> MAVLink mission items: the one mapping every file format and the driver share.

:func:`to_mavlink` gives the MISSION_ITEM list a route is flown as (the
``.plan`` and WPL writers write exactly these, and :mod:`mission.autopilot`
uploads exactly these through MAVSDK's MissionRaw), and :func:`from_mavlink`
is its inverse.  Commands we do not model come back as
:class:`~mission.spec.MavlinkItem`, so importing never loses an item.

The mapping (PX4/QGC conventions, params p1..p4, then x/y/z):

=================  =====================================================================
takeoff            NAV_TAKEOFF(22), frame GLOBAL_RELATIVE_ALT, x/y = home, p4 yaw NaN
waypoint           NAV_WAYPOINT(16): p1 hold s, p2 acceptance m, p3 0, p4 yaw deg (NaN = face next);
                   then DO_CHANGE_SPEED(178) when it has a speed; preceded by
                   DO_SET_ROI_LOCATION(195) / DO_SET_ROI_NONE(197) when the point of interest changes
loiter             NAV_LOITER_TIME(19) p1 s, or NAV_LOITER_TURNS(18) p1 turns; p3 radius (+ = clockwise)
speed              DO_CHANGE_SPEED(178): p1 1 (ground speed), p2 m/s, p3 -1 (throttle unchanged)
camera             DO_SET_CAM_TRIGG_DIST(206) p1 m, p3 1 (shoot now) / 0 to stop;
                   IMAGE_START_CAPTURE(2000) p2 s, or IMAGE_STOP_CAPTURE(2001)
land               NAV_LAND(21), x/y 0 when landing where it is
rtl                NAV_RETURN_TO_LAUNCH(20)
=================  =====================================================================

Altitude frames: GLOBAL_RELATIVE_ALT (3) for ``relative``, GLOBAL (0) for ``amsl``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as M

from flights.common.frames import GeoPoint
from mission.spec import (
    MAX_ROUTE_ITEMS,
    CameraItem,
    FenceCircle,
    FencePolygon,
    LandItem,
    LoiterItem,
    MavlinkItem,
    RallyPoint,
    RtlItem,
    SpeedItem,
    TakeoffItem,
    WaypointItem,
)

NAN = float("nan")

# MAV_CMD values
NAV_WAYPOINT, NAV_LOITER_TURNS, NAV_LOITER_TIME = (
    M.MAV_CMD_NAV_WAYPOINT,
    M.MAV_CMD_NAV_LOITER_TURNS,
    M.MAV_CMD_NAV_LOITER_TIME,
)
NAV_RTL, NAV_LAND, NAV_TAKEOFF = M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_TAKEOFF
DO_CHANGE_SPEED, DO_SET_ROI_LOCATION, DO_SET_ROI_NONE = (
    M.MAV_CMD_DO_CHANGE_SPEED,
    M.MAV_CMD_DO_SET_ROI_LOCATION,
    M.MAV_CMD_DO_SET_ROI_NONE,
)
DO_SET_CAM_TRIGG_DIST = M.MAV_CMD_DO_SET_CAM_TRIGG_DIST
IMAGE_START_CAPTURE, IMAGE_STOP_CAPTURE = M.MAV_CMD_IMAGE_START_CAPTURE, M.MAV_CMD_IMAGE_STOP_CAPTURE
FENCE_POLYGON_INCLUSION = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
FENCE_POLYGON_EXCLUSION = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION = (
    M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
    M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
)
RALLY_POINT = M.MAV_CMD_NAV_RALLY_POINT
# MAV_FRAME values
FRAME_GLOBAL, FRAME_MISSION, FRAME_GLOBAL_RELATIVE_ALT = (
    M.MAV_FRAME_GLOBAL,
    M.MAV_FRAME_MISSION,
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
)
# MAV_MISSION_TYPE values
MISSION, FENCE, RALLY = M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY
# A route item is at most 3 MAVLink items (ROI, waypoint, speed): a file with more than this many
# cannot be a route of MAX_ROUTE_ITEMS, however they group.
MAX_MAV_ITEMS = 3 * MAX_ROUTE_ITEMS

# frames whose x/y are lat/lon (degE7 in MISSION_ITEM_INT), whatever their altitude reference
LATLON_FRAMES = {
    M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    M.MAV_FRAME_GLOBAL_TERRAIN_ALT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
}  # fmt: skip
MODELLED = {
    NAV_WAYPOINT,
    NAV_LOITER_TURNS,
    NAV_LOITER_TIME,
    NAV_RTL,
    NAV_LAND,
    NAV_TAKEOFF,
    DO_CHANGE_SPEED,
    DO_SET_ROI_LOCATION,
    DO_SET_ROI_NONE,
    DO_SET_CAM_TRIGG_DIST,
    IMAGE_START_CAPTURE,
    IMAGE_STOP_CAPTURE,
}


@dataclass(frozen=True)
class MavItem:
    """One MAVLink mission item; x/y are degrees in global frames (the int form is degE7)."""

    command: int
    frame: int = FRAME_MISSION
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    autocontinue: bool = True
    mission_type: int = MISSION

    def same(self, other: MavItem) -> bool:
        """Equality that treats NaN params as equal."""
        return (self.command, self.frame, self.autocontinue, self.mission_type) == (
            other.command,
            other.frame,
            other.autocontinue,
            other.mission_type,
        ) and all(
            _feq(a, b)
            for a, b in zip(self.params + (self.x, self.y, self.z), other.params + (other.x, other.y, other.z))
        )

    def int_xy(self) -> tuple[int, int]:
        """x/y as MISSION_ITEM_INT carries them."""
        if self.frame in LATLON_FRAMES:
            return round(self.x * 1e7), round(self.y * 1e7)
        return round(self.x), round(self.y)


def _feq(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def _nan(v: float | None) -> float:
    return NAN if v is None else float(v)


def _none(v: float) -> float | None:
    return None if math.isnan(v) else float(v)


def _alt_frame(item) -> int:
    return FRAME_GLOBAL if item.alt_mode == "amsl" else FRAME_GLOBAL_RELATIVE_ALT


def _poi(item: WaypointItem):
    return (item.poi_lat, item.poi_lon, item.poi_alt) if item.yaw_mode == "poi" else None


def to_mavlink(items, home: GeoPoint) -> list[MavItem]:
    """The MAVLink mission items a route's items are flown as (no home item; PX4 numbering)."""
    return [m for _, m in to_mavlink_indexed(items, home)]


def to_mavlink_indexed(items, home: GeoPoint) -> list[tuple[int, MavItem]]:
    """:func:`to_mavlink`, each MAVLink item paired with the index of the route item it comes from."""
    indexed: list[tuple[int, MavItem]] = []
    out: list[MavItem] = []
    roi = None
    for index, item in enumerate(items):
        start = len(out)
        _emit(item, home, out, roi)
        roi = _poi(item) if isinstance(item, WaypointItem) else roi
        indexed.extend((index, m) for m in out[start:])
    return indexed


def _emit(item, home: GeoPoint, out: list[MavItem], roi) -> None:
    """Append the MAVLink items of one route item (``roi``: the point of interest in force)."""
    if isinstance(item, TakeoffItem):
        lat, lon = (home.lat, home.lon) if item.lat is None else (item.lat, item.lon)
        out.append(MavItem(NAV_TAKEOFF, FRAME_GLOBAL_RELATIVE_ALT, (0.0, 0.0, 0.0, NAN), lat, lon, item.alt))
    elif isinstance(item, WaypointItem):
        poi = _poi(item)
        if poi != roi:
            if poi is None:
                out.append(MavItem(DO_SET_ROI_NONE, FRAME_MISSION))
            else:
                out.append(MavItem(DO_SET_ROI_LOCATION, FRAME_GLOBAL_RELATIVE_ALT, (0.0, 0.0, 0.0, 0.0), *poi))
        yaw = item.heading_deg if item.yaw_mode == "fixed" else NAN
        out.append(
            MavItem(
                NAV_WAYPOINT,
                _alt_frame(item),
                (item.hold, item.acceptance_radius, 0.0, yaw),
                item.lat,
                item.lon,
                item.alt,
            )
        )
        if item.speed is not None:
            out.append(MavItem(DO_CHANGE_SPEED, FRAME_MISSION, (1.0, item.speed, -1.0, 0.0)))
    elif isinstance(item, LoiterItem):
        radius = item.radius if item.clockwise else -item.radius
        if item.turns is not None:
            cmd, p1 = NAV_LOITER_TURNS, item.turns
        else:
            cmd, p1 = NAV_LOITER_TIME, item.time
        out.append(MavItem(cmd, _alt_frame(item), (p1, 0.0, radius, NAN), item.lat, item.lon, item.alt))
    elif isinstance(item, SpeedItem):
        out.append(MavItem(DO_CHANGE_SPEED, FRAME_MISSION, (1.0, item.speed, -1.0, 0.0)))
    elif isinstance(item, CameraItem):
        if item.mode == "distance":
            shoot = 1.0 if item.value > 0 else 0.0
            out.append(MavItem(DO_SET_CAM_TRIGG_DIST, FRAME_MISSION, (item.value, 0.0, shoot, 0.0)))
        elif item.value > 0:
            out.append(MavItem(IMAGE_START_CAPTURE, FRAME_MISSION, (0.0, item.value, 0.0, 0.0)))
        else:
            out.append(MavItem(IMAGE_STOP_CAPTURE, FRAME_MISSION, (0.0, 0.0, 0.0, 0.0)))
    elif isinstance(item, LandItem):
        lat, lon = (item.lat, item.lon) if item.lat is not None else (0.0, 0.0)
        out.append(MavItem(NAV_LAND, FRAME_GLOBAL_RELATIVE_ALT, (0.0, 0.0, 0.0, NAN), lat, lon, 0.0))
    elif isinstance(item, RtlItem):
        out.append(MavItem(NAV_RTL, FRAME_MISSION))
    elif isinstance(item, MavlinkItem):
        out.append(
            MavItem(
                item.command,
                item.frame,
                tuple(_nan(p) for p in item.params),
                item.x,
                item.y,
                item.z,
                item.autocontinue,
            )
        )
    else:
        raise TypeError(f"not a route item: {item!r}")


def from_mavlink(mav: list[MavItem], home: GeoPoint | None = None) -> list:
    """Route items from MAVLink mission items (the inverse of :func:`to_mavlink`).

    Only items exactly as :func:`to_mavlink` writes them become typed items
    (same params, frames, autocontinue); anything else is kept verbatim as a
    :class:`~mission.spec.MavlinkItem`, so nothing an import reads is lost or
    changed on the way back out.  ``home`` tells a take-off at home (no
    position of its own) from one with a stored position.
    """
    out: list = []
    roi = None
    k = 0
    while k < len(mav):
        m = mav[k]
        nxt = mav[k + 1] if k + 1 < len(mav) else None
        p1, p2, p3, p4 = m.params
        alt_mode = "amsl" if m.frame == FRAME_GLOBAL else "relative"
        positioned = m.frame in (FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT) and m.autocontinue
        plain = m.frame == FRAME_MISSION and m.autocontinue and (m.x, m.y, m.z) == (0.0, 0.0, 0.0)
        new_roi = (m.x, m.y, m.z) if m.command == DO_SET_ROI_LOCATION else None
        if _is_roi(m) and new_roi != roi and nxt is not None and _is_waypoint(nxt):
            # A change of point of interest right before a waypoint is how to_mavlink writes a
            # waypoint's yaw_mode: poi; any other ROI item stays a raw item.
            roi = new_roi
        elif m.command == NAV_TAKEOFF and m.frame == FRAME_GLOBAL_RELATIVE_ALT and m.autocontinue and _zero3_nan(m):
            at_home = home is not None and abs(m.x - home.lat) < 1.5e-7 and abs(m.y - home.lon) < 1.5e-7
            out.append(TakeoffItem(alt=m.z) if at_home else TakeoffItem(alt=m.z, lat=m.x, lon=m.y))
        elif _is_waypoint(m):
            kw = dict(lat=m.x, lon=m.y, alt=m.z, alt_mode=alt_mode, hold=p1, acceptance_radius=p2)
            if roi is not None:
                kw.update(yaw_mode="poi", poi_lat=roi[0], poi_lon=roi[1], poi_alt=roi[2])
            elif not math.isnan(p4):
                kw.update(yaw_mode="fixed", heading_deg=p4)
            if nxt is not None and _is_speed(nxt):
                kw["speed"] = nxt.params[1]
                k += 1
            out.append(WaypointItem(**kw))
        elif (
            m.command in (NAV_LOITER_TIME, NAV_LOITER_TURNS)
            and positioned
            and p2 == 0.0
            and math.isnan(p4)
            and math.isfinite(p1)  # an unset (NaN) time, turns or radius stays a raw item, never a NaN field
            and math.isfinite(p3)
        ):
            kw = dict(
                lat=m.x, lon=m.y, alt=m.z, alt_mode=alt_mode, radius=abs(p3), clockwise=math.copysign(1.0, p3) > 0
            )
            kw["time" if m.command == NAV_LOITER_TIME else "turns"] = p1
            out.append(LoiterItem(**kw))
        elif _is_speed(m):
            out.append(SpeedItem(speed=p2))
        elif (
            plain
            and m.command == DO_SET_CAM_TRIGG_DIST
            and math.isfinite(p1)
            and m.params[1:] == (0.0, 1.0 if p1 > 0 else 0.0, 0.0)
        ):
            out.append(CameraItem("distance", p1))
        elif plain and m.command == IMAGE_START_CAPTURE and (p1, p3, p4) == (0.0, 0.0, 0.0) and p2 > 0:
            out.append(CameraItem("interval", p2))
        elif plain and m.command == IMAGE_STOP_CAPTURE and m.params == (0.0, 0.0, 0.0, 0.0):
            out.append(CameraItem("interval", 0.0))
        elif (
            m.command == NAV_LAND
            and m.frame == FRAME_GLOBAL_RELATIVE_ALT
            and m.autocontinue
            and _zero3_nan(m)
            and m.z == 0.0
        ):
            if m.x == 0.0 and m.y == 0.0:
                out.append(LandItem())
            else:
                out.append(LandItem(lat=m.x, lon=m.y))
        elif m.command == NAV_RTL and plain and m.params == (0.0, 0.0, 0.0, 0.0):
            out.append(RtlItem())
        else:
            out.append(
                MavlinkItem(m.command, m.frame, tuple(_none(p) for p in m.params), m.x, m.y, m.z, m.autocontinue)
            )
        k += 1
    return out


def _zero3_nan(m: MavItem) -> bool:
    return m.params[:3] == (0.0, 0.0, 0.0) and math.isnan(m.params[3])


def _is_waypoint(m: MavItem) -> bool:
    return (
        m.command == NAV_WAYPOINT
        and m.frame in (FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT)
        and m.autocontinue
        and m.params[2] == 0.0
        and m.params[0] >= 0.0
        and m.params[1] >= 0.0
    )


def _is_roi(m: MavItem) -> bool:
    if not m.autocontinue:
        return False
    if m.command == DO_SET_ROI_LOCATION:
        return m.frame == FRAME_GLOBAL_RELATIVE_ALT and m.params == (0.0, 0.0, 0.0, 0.0)
    return (
        m.command == DO_SET_ROI_NONE
        and m.frame == FRAME_MISSION
        and m.params == (0.0, 0.0, 0.0, 0.0)
        and (m.x, m.y, m.z) == (0.0, 0.0, 0.0)
    )


def _is_speed(m: MavItem) -> bool:
    return (
        m.command == DO_CHANGE_SPEED
        and m.frame == FRAME_MISSION
        and m.autocontinue
        and m.params[0] == 1.0
        and m.params[1] > 0
        and m.params[2:] == (-1.0, 0.0)
        and (m.x, m.y, m.z) == (0.0, 0.0, 0.0)
    )


# ---------------------------------------------------------------------------
# Fence and rally points (MAV_MISSION_TYPE_FENCE / _RALLY)
# ---------------------------------------------------------------------------


def fence_to_mavlink(geofence) -> list[MavItem]:
    """Fence polygons and circles as MAVLink fence items (one item per polygon vertex)."""
    out = []
    for group, poly in enumerate(geofence.polygons):
        cmd = FENCE_POLYGON_INCLUSION if poly.inclusion else FENCE_POLYGON_EXCLUSION
        n = float(len(poly.points))
        for lat, lon in poly.points:
            out.append(MavItem(cmd, FRAME_GLOBAL, (n, float(group), 0.0, 0.0), lat, lon, 0.0, False, FENCE))
    for group, circle in enumerate(geofence.circles, start=len(geofence.polygons)):
        cmd = FENCE_CIRCLE_INCLUSION if circle.inclusion else FENCE_CIRCLE_EXCLUSION
        out.append(
            MavItem(
                cmd, FRAME_GLOBAL, (circle.radius, float(group), 0.0, 0.0), circle.lat, circle.lon, 0.0, False, FENCE
            )
        )
    return out


def fence_from_mavlink(items: list[MavItem]) -> tuple[tuple[FencePolygon, ...], tuple[FenceCircle, ...]]:
    polygons, circles = [], []
    k = 0
    while k < len(items):
        m = items[k]
        if m.command in (FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION):
            n = int(m.params[0])
            pts = tuple((v.x, v.y) for v in items[k : k + n])
            polygons.append(FencePolygon(pts, m.command == FENCE_POLYGON_INCLUSION))
            k += max(n, 1)
            continue
        if m.command in (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION):
            circles.append(FenceCircle(m.x, m.y, m.params[0], m.command == FENCE_CIRCLE_INCLUSION))
        k += 1
    return tuple(polygons), tuple(circles)


def rally_to_mavlink(rally) -> list[MavItem]:
    return [
        MavItem(RALLY_POINT, FRAME_GLOBAL_RELATIVE_ALT, (0.0, 0.0, 0.0, 0.0), r.lat, r.lon, r.alt, False, RALLY)
        for r in rally
    ]


def rally_from_mavlink(items: list[MavItem]) -> tuple[RallyPoint, ...]:
    return tuple(RallyPoint(lat=m.x, lon=m.y, alt=m.z) for m in items if m.command == RALLY_POINT)
