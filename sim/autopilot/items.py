"""Mission items as uploaded: the :class:`MissionItem` record, the MAV_CMD / MAV_FRAME numbers the sim knows, positions.

Three lists are stored (the mission protocol's mission types): 0 the
mission, 1 the geofence, 2 the rally points.  An item keeps exactly what was
uploaded, so a download returns it bit for bit; the helpers here turn one
into local NED at the sim's origin.
"""

from __future__ import annotations

from dataclasses import dataclass

from flights.common.frames import GeoPoint, geodetic_to_ned

# MAVLink commands the mission executor understands.
NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RTL, NAV_LAND, NAV_TAKEOFF = 16, 17, 19, 20, 21, 22
NAV_SPLINE_WAYPOINT, NAV_DELAY = 82, 93
DO_JUMP, DO_CHANGE_SPEED, CONDITION_DELAY, CONDITION_YAW = 177, 178, 112, 115
# Accepted in missions and skipped: ROI, camera, gimbal, land-start marker, video.
SKIPPED_COMMANDS = {189, 195, 196, 197, 201, 203, 205, 206, 214, 1000, 1001, 2000, 2001, 2003, 2004, 2500, 2501, 530}
MISSION_COMMANDS = {
    NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RTL, NAV_LAND, NAV_TAKEOFF, NAV_SPLINE_WAYPOINT,
    NAV_DELAY, DO_JUMP, DO_CHANGE_SPEED, CONDITION_DELAY, CONDITION_YAW,
} | SKIPPED_COMMANDS  # fmt: skip
FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION, FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION = (
    5001,
    5002,
    5003,
    5004,
)
FENCE_COMMANDS = {FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION, FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION}
RALLY_POINT = 5100
RALLY_COMMANDS = {RALLY_POINT}
MISSION_FRAME = 2  # MAV_FRAME_MISSION: no position
GLOBAL_FRAMES = {0, 5}  # z is AMSL
RELATIVE_FRAMES = {3, 6, 10, 11}  # z above home (terrain frames too: the sim's ground is flat)
MISSION_FRAMES = GLOBAL_FRAMES | RELATIVE_FRAMES | {MISSION_FRAME}


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT, exactly as uploaded (so a download returns it bit for bit)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = 0


def item_ned(item: MissionItem, origin: GeoPoint, home_alt: float) -> tuple[float, float, float] | None:
    """Local NED of a positional item (None when it has no position: lat = lon = 0)."""
    if item.frame == MISSION_FRAME or (item.x == 0 and item.y == 0):
        return None
    lat, lon = item.x * 1e-7, item.y * 1e-7
    if item.frame in GLOBAL_FRAMES:
        alt = item.z
    else:
        alt = home_alt + item.z
    n, e, d = geodetic_to_ned(lat, lon, alt, origin)
    return float(n), float(e), float(d)


def item_height(item: MissionItem, home_alt: float) -> float:
    """The item's altitude as a height above home, m."""
    return item.z - home_alt if item.frame in GLOBAL_FRAMES else item.z


def item_north_east(item: MissionItem, origin: GeoPoint) -> tuple[float, float]:
    """(north, east) of the item's lat/lon from the origin, m (fence vertices, rally points)."""
    n, e, _ = geodetic_to_ned(item.x * 1e-7, item.y * 1e-7, origin.alt, origin)
    return float(n), float(e)
