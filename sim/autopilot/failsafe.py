"""The failsafe table: which failure, under which action parameter, switches to which mode, as data.

PX4 names the reaction to each failure with a parameter: NAV_DLL_ACT (GCS
link loss), COM_LOW_BAT_ACT (low and critical battery), GF_ACTION (geofence),
COM_ACT_FAIL_ACT (a failed motor); a GPS loss always descends.  Each row of
:data:`TABLE` lists, for one failure and one parameter value, the reactions
to try in order: the first whose condition holds (``needs_gps``) is the one,
and it does nothing when the vehicle is already in one of its ``skip_in``
modes.  Values the table does not list (PX4's terminate / disarm / lockdown,
"warn only") switch nothing; the commander still says what happened.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum, IntEnum

from sim.autopilot.status import FlightMode

HOLD, RTL, LAND = FlightMode.HOLD, FlightMode.RTL, FlightMode.LAND


class Failsafe(Enum):
    GPS_LOSS = "gps loss"
    LINK_LOSS = "gcs link loss"
    BATTERY_LOW = "low battery"
    BATTERY_CRITICAL = "critical battery"
    GEOFENCE = "geofence breach"
    MOTOR_FAILURE = "motor failure"


class LinkLossAction(IntEnum):
    """NAV_DLL_ACT (4..6 are accepted by the parameter and do nothing here)."""

    DISABLED = 0
    HOLD = 1
    RETURN = 2
    LAND = 3


class LowBatteryAction(IntEnum):
    """COM_LOW_BAT_ACT."""

    WARN = 0
    RETURN = 1
    LAND = 2
    RETURN_THEN_LAND = 3  # return at BAT_LOW_THR, land at BAT_CRIT_THR


class GeofenceAction(IntEnum):
    """GF_ACTION."""

    NONE = 0
    WARN = 1
    HOLD = 2
    RETURN = 3
    TERMINATE = 4  # not simulated: warns only
    LAND = 5


class MotorFailureAction(IntEnum):
    """COM_ACT_FAIL_ACT."""

    NONE = 0
    HOLD = 1
    LAND = 2
    RETURN = 3
    TERMINATE = 4  # not simulated: the mixer flies on around the motor


@dataclass(frozen=True)
class Reaction:
    mode: FlightMode
    text: str = ""  # the warning STATUSTEXT said on switching ("" says nothing)
    needs_gps: bool = False  # without a GPS position estimate the next reaction of the row applies
    skip_in: frozenset[FlightMode] = frozenset()  # already in one of these: do nothing


# Which parameter chooses the action (None: there is no choice).
PARAM: dict[Failsafe, str | None] = {
    Failsafe.GPS_LOSS: None,
    Failsafe.LINK_LOSS: "NAV_DLL_ACT",
    Failsafe.BATTERY_LOW: "COM_LOW_BAT_ACT",
    Failsafe.BATTERY_CRITICAL: "COM_LOW_BAT_ACT",
    Failsafe.GEOFENCE: "GF_ACTION",
    Failsafe.MOTOR_FAILURE: "COM_ACT_FAIL_ACT",
}

_RETURN_BATTERY = "Failsafe: returning (battery)"
_LAND_BATTERY = "Failsafe: landing (battery)"

TABLE: dict[Failsafe, dict[int, tuple[Reaction, ...]]] = {
    Failsafe.GPS_LOSS: {0: (Reaction(LAND, "GPS lost: descending to land"),)},
    Failsafe.LINK_LOSS: {
        LinkLossAction.HOLD: (Reaction(HOLD, "Failsafe: holding"),),
        LinkLossAction.RETURN: (
            Reaction(RTL, "Failsafe: returning to launch", needs_gps=True),
            Reaction(LAND, "Failsafe: landing"),
        ),
        LinkLossAction.LAND: (Reaction(LAND, "Failsafe: landing"),),
    },
    Failsafe.BATTERY_LOW: {
        LowBatteryAction.RETURN: (Reaction(RTL, _RETURN_BATTERY, needs_gps=True, skip_in=frozenset({LAND})),),
        LowBatteryAction.LAND: (Reaction(LAND, _LAND_BATTERY),),
        LowBatteryAction.RETURN_THEN_LAND: (Reaction(RTL, _RETURN_BATTERY, needs_gps=True, skip_in=frozenset({LAND})),),
    },
    Failsafe.BATTERY_CRITICAL: {
        LowBatteryAction.RETURN: (Reaction(RTL, _RETURN_BATTERY, skip_in=frozenset({LAND})),),
        LowBatteryAction.LAND: (Reaction(LAND, _LAND_BATTERY),),
        LowBatteryAction.RETURN_THEN_LAND: (Reaction(LAND, _LAND_BATTERY),),
    },
    Failsafe.GEOFENCE: {
        GeofenceAction.HOLD: (Reaction(HOLD),),
        GeofenceAction.RETURN: (Reaction(RTL, "Failsafe: returning (geofence)", skip_in=frozenset({RTL, LAND})),),
        GeofenceAction.LAND: (Reaction(LAND, "Failsafe: landing (geofence)"),),
    },
    Failsafe.MOTOR_FAILURE: {
        MotorFailureAction.HOLD: (Reaction(HOLD, "Motor failure: holding"),),
        MotorFailureAction.LAND: (Reaction(LAND, "Motor failure: landing"),),
        MotorFailureAction.RETURN: (Reaction(RTL, "Motor failure: returning"),),
    },
}


def reaction(failsafe: Failsafe, action: int, mode: FlightMode, gps_valid: bool) -> Reaction | None:
    """The reaction to ``failsafe`` under parameter value ``action`` in ``mode``; None: switch nothing."""
    for r in TABLE[failsafe].get(action, ()):
        if r.needs_gps and not gps_valid:
            continue
        return None if mode in r.skip_in else r
    return None


def action_of(failsafe: Failsafe, params) -> int:
    """The value of the parameter that chooses ``failsafe``'s action (0 where there is none)."""
    name = PARAM[failsafe]
    return 0 if name is None else int(params[name])
