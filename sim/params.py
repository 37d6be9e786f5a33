"""The autopilot's parameters: PX4 names, types, defaults, ranges; what the MAVLink parameter protocol serves.

Names and meanings follow PX4 so that QGC/MAVSDK code written for PX4 works
unchanged (``MIS_TAKEOFF_ALT`` is what MAVSDK's ``set_takeoff_altitude``
writes).  Defaults are PX4's, except where noted in the description.
INT32 parameters travel "bytewise" (their bits in the float field), as PX4
sends them; :mod:`sim.mavlink.parameters` does the encoding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ParamDef:
    name: str
    kind: type  # int or float
    default: float
    lo: float
    hi: float
    doc: str


_DEFS = [
    ParamDef("MIS_TAKEOFF_ALT", float, 2.5, 0.5, 200.0, "takeoff altitude above home, m"),
    ParamDef("MPC_XY_CRUISE", float, 5.0, 0.5, 20.0, "horizontal cruise speed in missions, m/s"),
    ParamDef("MPC_XY_VEL_MAX", float, 12.0, 0.5, 20.0, "horizontal speed limit, m/s"),
    ParamDef("MPC_Z_VEL_MAX_UP", float, 3.0, 0.5, 8.0, "climb rate limit, m/s"),
    ParamDef("MPC_Z_VEL_MAX_DN", float, 1.5, 0.5, 4.0, "descent rate limit, m/s"),
    ParamDef("MPC_LAND_SPEED", float, 0.7, 0.2, 2.0, "final landing descent rate, m/s"),
    ParamDef("MPC_LAND_ALT1", float, 10.0, 0.0, 122.0, "below this height descent slows towards MPC_LAND_SPEED, m"),
    ParamDef("MPC_LAND_ALT2", float, 5.0, 0.0, 122.0, "below this height descent is MPC_LAND_SPEED, m"),
    ParamDef("MPC_TILTMAX_AIR", float, 35.0, 20.0, 60.0, "maximum tilt in flight, deg"),
    ParamDef("NAV_ACC_RAD", float, 2.0, 0.05, 200.0, "default waypoint acceptance radius, m"),
    ParamDef("NAV_MC_ALT_RAD", float, 0.8, 0.05, 10.0, "altitude acceptance for waypoints, m"),
    ParamDef("RTL_RETURN_ALT", float, 60.0, 0.0, 500.0, "RTL climbs to at least this height above home, m"),
    ParamDef("RTL_DESCEND_ALT", float, 30.0, 2.0, 500.0, "RTL descends to this height over home before landing, m"),
    ParamDef("RTL_LAND_DELAY", float, 0.0, -1.0, 300.0, "hover over home before landing, s (-1: forever)"),
    ParamDef("NAV_DLL_ACT", int, 2, 0, 6, "GCS link-loss action: 0 off, 1 hold, 2 return, 3 land (PX4's default is 0)"),
    ParamDef("COM_DL_LOSS_T", int, 10, 5, 300, "GCS link loss after this long without a GCS heartbeat (wall clock), s"),
    ParamDef("COM_DISARM_LAND", float, 2.0, -1.0, 20.0, "auto-disarm this long after landing, s"),
    ParamDef(
        "COM_LOW_BAT_ACT", int, 3, 0, 3, "battery failsafe: 0 warn, 1 return, 2 land, 3 return at low, land at critical"
    ),
    ParamDef(
        "COM_ACT_FAIL_ACT", int, 2, 0, 4, "motor failure action: 0 none, 1 hold, 2 land, 3 return (PX4 default 0)"
    ),
    ParamDef("BAT_LOW_THR", float, 0.15, 0.12, 0.5, "low battery threshold, fraction remaining"),
    ParamDef("BAT_CRIT_THR", float, 0.07, 0.05, 0.25, "critical battery threshold, fraction remaining"),
    ParamDef("BAT_EMERGEN_THR", float, 0.05, 0.03, 0.1, "emergency battery threshold, fraction remaining"),
    ParamDef("BAT1_CAPACITY", float, 16000.0, 100.0, 100000.0, "pack capacity, mAh"),
    ParamDef("BAT1_N_CELLS", int, 6, 1, 14, "cells in series"),
    ParamDef("GF_ACTION", int, 3, 0, 5, "geofence action: 0 none, 1 warn, 2 hold, 3 return, 5 land (PX4 default 2)"),
    ParamDef("GF_MAX_HOR_DIST", float, 0.0, 0.0, 10000.0, "maximum distance from home, m (0: off)"),
    ParamDef("GF_MAX_VER_DIST", float, 0.0, 0.0, 10000.0, "maximum height above home, m (0: off)"),
    ParamDef("MAV_SYS_ID", int, 1, 1, 250, "MAVLink system id"),
    ParamDef("SYS_AUTOSTART", int, 6001, 0, 9999999, "airframe (6001: generic octocopter X)"),
]

DEFS: dict[str, ParamDef] = {d.name: d for d in _DEFS}


class Params:
    """Current values; ``set`` validates and returns whether the value was taken."""

    def __init__(self, overrides: dict | None = None):
        self.values: dict[str, float] = {d.name: d.default for d in _DEFS}
        for k, v in (overrides or {}).items():
            if not self.set(k, v):
                raise ValueError(f"parameter {k}={v!r} is unknown or out of range")

    def names(self) -> list[str]:
        return list(self.values)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def set(self, name: str, value) -> bool:
        d = DEFS.get(name)
        try:
            value = float(value)
        except (TypeError, ValueError):
            return False
        if d is None or math.isnan(value) or not d.lo <= value <= d.hi:
            return False
        if d.kind is int:
            if value != int(value):
                return False
            value = int(value)
        self.values[name] = value
        return True
