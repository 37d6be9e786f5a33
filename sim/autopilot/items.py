"""Mission items as uploaded: the :class:`MissionItem` record, the MAV_CMD / MAV_FRAME sets the sim knows, positions.

Three lists are stored (the mission protocol's mission types): 0 the
mission, 1 the geofence, 2 the rally points.  An item keeps exactly what was
uploaded, so a download returns it bit for bit; the helpers here turn one
into local NED at the sim's origin.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as M

from flights.common.frames import GeoPoint, geodetic_to_ned

# MAVLink commands the mission executor understands.
NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME = (
    M.MAV_CMD_NAV_WAYPOINT,
    M.MAV_CMD_NAV_LOITER_UNLIM,
    M.MAV_CMD_NAV_LOITER_TIME,
)
NAV_RTL, NAV_LAND, NAV_TAKEOFF = M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_TAKEOFF
NAV_SPLINE_WAYPOINT, NAV_DELAY = M.MAV_CMD_NAV_SPLINE_WAYPOINT, M.MAV_CMD_NAV_DELAY
DO_JUMP, DO_CHANGE_SPEED = M.MAV_CMD_DO_JUMP, M.MAV_CMD_DO_CHANGE_SPEED
CONDITION_DELAY, CONDITION_YAW = M.MAV_CMD_CONDITION_DELAY, M.MAV_CMD_CONDITION_YAW
# MAV_MISSION_TYPE: which of the autopilot's three lists an upload fills
MISSION_ITEMS, FENCE_ITEMS, RALLY_ITEMS = M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY

# Accepted in missions and skipped: ROI, camera, gimbal, land-start marker, video.
SKIPPED_COMMANDS = {
    M.MAV_CMD_DO_LAND_START, M.MAV_CMD_DO_SET_ROI_LOCATION, M.MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET,
    M.MAV_CMD_DO_SET_ROI_NONE, M.MAV_CMD_DO_SET_ROI, M.MAV_CMD_DO_DIGICAM_CONTROL, M.MAV_CMD_DO_MOUNT_CONTROL,
    M.MAV_CMD_DO_SET_CAM_TRIGG_DIST, M.MAV_CMD_DO_SET_CAM_TRIGG_INTERVAL, M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
    M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, M.MAV_CMD_IMAGE_START_CAPTURE, M.MAV_CMD_IMAGE_STOP_CAPTURE,
    M.MAV_CMD_DO_TRIGGER_CONTROL, M.MAV_CMD_CAMERA_TRACK_POINT, M.MAV_CMD_VIDEO_START_CAPTURE,
    M.MAV_CMD_VIDEO_STOP_CAPTURE, M.MAV_CMD_SET_CAMERA_MODE,
}  # fmt: skip
MISSION_COMMANDS = {
    NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RTL, NAV_LAND, NAV_TAKEOFF, NAV_SPLINE_WAYPOINT,
    NAV_DELAY, DO_JUMP, DO_CHANGE_SPEED, CONDITION_DELAY, CONDITION_YAW,
} | SKIPPED_COMMANDS  # fmt: skip
FENCE_POLYGON_INCLUSION = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
FENCE_POLYGON_EXCLUSION = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION = (
    M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
    M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
)
FENCE_COMMANDS = {FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION, FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION}
RALLY_POINT = M.MAV_CMD_NAV_RALLY_POINT
RALLY_COMMANDS = {RALLY_POINT}

# MAVLink frames, by what z means (x/y are lat/lon in all but MISSION_FRAME).
MISSION_FRAME = M.MAV_FRAME_MISSION  # no position
AMSL_FRAMES = {M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT}  # z above mean sea level
# z above home (the terrain frames too: the sim's ground is flat)
RELATIVE_ALT_FRAMES = {
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    M.MAV_FRAME_GLOBAL_TERRAIN_ALT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
}  # fmt: skip
LATLON_FRAMES = AMSL_FRAMES | RELATIVE_ALT_FRAMES  # x/y are lat/lon (degE7)
KNOWN_FRAMES = LATLON_FRAMES | {MISSION_FRAME}  # every frame an uploaded item may use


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
    if item.frame in AMSL_FRAMES:
        alt = item.z
    else:
        alt = home_alt + item.z
    n, e, d = geodetic_to_ned(lat, lon, alt, origin)
    return float(n), float(e), float(d)


def item_height(item: MissionItem, home_alt: float) -> float:
    """The item's altitude as a height above home, m."""
    return item.z - home_alt if item.frame in AMSL_FRAMES else item.z


def item_north_east(item: MissionItem, origin: GeoPoint) -> tuple[float, float]:
    """(north, east) of the item's lat/lon from the origin, m (fence vertices, rally points)."""
    n, e, _ = geodetic_to_ned(item.x * 1e-7, item.y * 1e-7, origin.alt, origin)
    return float(n), float(e)
