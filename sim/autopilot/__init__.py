"""The sim's PX4-style autopilot: commander, navigator (one module per mode), geofence, land detector, at 50 Hz.

Laid out as PX4's commander and navigator::

    status.py         VehicleStatus (what the rest of the sim reads) and its enums
    items.py          MissionItem and the MAV_CMD / MAV_FRAME sets (from pymavlink)
    commander.py      arming and its checks, mode requests, failsafe checks
    failsafe.py       the failsafe table: NAV_DLL_ACT / COM_LOW_BAT_ACT / GF_ACTION / COM_ACT_FAIL_ACT -> mode
    geofence.py       GF_MAX_HOR/VER_DIST and the uploaded fence
    land_detector.py  in air / landed, auto-disarm
    navigator/        the active mode, and hold, takeoff, mission, rtl, land, offboard
    autopilot.py      Autopilot: the three together, as the simulator and the endpoint use them

Modes and their PX4 custom-mode encoding (``(main << 16) | (sub << 24)``):
HOLD = AUTO.LOITER, MISSION = AUTO.MISSION, RTL = AUTO.RTL, LAND = AUTO.LAND
(also used for the GPS-loss descent, as PX4's "Descend" reports it), TAKEOFF
= AUTO.TAKEOFF, OFFBOARD, POSCTL (holds position: there are no sticks).
"""

from sim.autopilot.autopilot import Autopilot
from sim.autopilot.items import (
    AMSL_FRAMES,
    CONDITION_DELAY,
    CONDITION_YAW,
    DO_CHANGE_SPEED,
    DO_JUMP,
    FENCE_COMMANDS,
    KNOWN_FRAMES,
    LATLON_FRAMES,
    MISSION_COMMANDS,
    MISSION_FRAME,
    NAV_DELAY,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_UNLIM,
    NAV_RTL,
    NAV_SPLINE_WAYPOINT,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    RALLY_COMMANDS,
    RELATIVE_ALT_FRAMES,
    SKIPPED_COMMANDS,
    MissionItem,
)
from sim.autopilot.status import (
    MODE_BY_PX4,
    PX4_MODES,
    BatteryWarning,
    FlightMode,
    LandedState,
    MissionState,
    Motors,
    Severity,
    VehicleStatus,
)

__all__ = [
    "CONDITION_DELAY",
    "CONDITION_YAW",
    "DO_CHANGE_SPEED",
    "DO_JUMP",
    "FENCE_COMMANDS",
    "AMSL_FRAMES",
    "MISSION_COMMANDS",
    "KNOWN_FRAMES",
    "LATLON_FRAMES",
    "MISSION_FRAME",
    "MODE_BY_PX4",
    "NAV_DELAY",
    "NAV_LAND",
    "NAV_LOITER_TIME",
    "NAV_LOITER_UNLIM",
    "NAV_RTL",
    "NAV_SPLINE_WAYPOINT",
    "NAV_TAKEOFF",
    "NAV_WAYPOINT",
    "PX4_MODES",
    "RALLY_COMMANDS",
    "RELATIVE_ALT_FRAMES",
    "SKIPPED_COMMANDS",
    "Autopilot",
    "BatteryWarning",
    "FlightMode",
    "LandedState",
    "MissionItem",
    "MissionState",
    "Motors",
    "Severity",
    "VehicleStatus",
]
