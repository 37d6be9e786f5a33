"""MAVLink mission items as ArduPilot (and Mission Planner, which writes for it) means them.

ArduCopter reads some values as "unset" rather than as numbers
(``ModeAuto::loc_from_cmd``): a NAV item's latitude and longitude both 0
mean "where the vehicle is" (the previous position), and altitude 0 means
"the current altitude".  :func:`as_ardupilot_flies` replaces those by the
positions the vehicle would fly, and rewrites ArduPilot's spellings of
take-off, landing, RTL and speed items into the one form
:func:`mission.mavlink.from_mavlink` types:

* ``NAV_TAKEOFF``: climbs where the vehicle stands; pitch (p1, a plane's)
  and yaw (p4) 0 are ignored; an AMSL (frame 0) altitude is made relative.
* ``NAV_WAYPOINT`` / ``NAV_LOITER_*``: p4 0 is "unset" (Copter does not yaw
  to north for it), so the vehicle faces its next waypoint.
* ``NAV_LAND``: at its position, or where the vehicle is when x/y are 0.
* ``NAV_RTL``: in any frame (ArduPilot stores no position for it).
* ``DO_CHANGE_SPEED``: speed type 0 or 1 (air/ground: the same for a copter).

Only an exact ``+0.0`` is "unset": :func:`keep_zeros` writes a real zero
(a waypoint at 0 m, a heading of north, home at (0, 0)) as ``-0.0``, which
every reader parses as the same number, so our own WPL files round-trip.
"""

from __future__ import annotations

import dataclasses
import math

from flights.common.frames import GeoPoint
from mission.mavlink import (
    DO_CHANGE_SPEED,
    FRAME_GLOBAL,
    FRAME_GLOBAL_RELATIVE_ALT,
    FRAME_MISSION,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_TURNS,
    NAV_RTL,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    MavItem,
)

NAN = float("nan")
NAV_LOITER_UNLIM, NAV_SPLINE_WAYPOINT = 17, 82
_POSITIONED = {NAV_WAYPOINT, NAV_LOITER_TURNS, NAV_LOITER_TIME}
# Items that move the vehicle but stay raw items: followed for "the previous position", never rewritten.
_MOVES = {NAV_LOITER_UNLIM, NAV_SPLINE_WAYPOINT, 31}


def unset(v: float) -> bool:
    """ArduPilot's "not given": an exact +0 (``-0.0`` is our writer's real zero)."""
    return v == 0.0 and not math.copysign(1.0, v) < 0


def as_ardupilot_flies(mav: list[MavItem], home: GeoPoint) -> list[MavItem]:
    """The items with every "unset" position and altitude resolved the way ArduCopter flies them."""
    lat, lon, rel = home.lat, home.lon, 0.0  # where the vehicle is: on the ground at home
    out = []
    for m in mav:
        alt_frame = m.frame in (FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT)
        if m.command in _POSITIONED and alt_frame and m.autocontinue:
            x, y = (lat, lon) if unset(m.x) and unset(m.y) else (m.x, m.y)
            z = m.z
            if unset(z):  # "current altitude", in the item's own frame
                z = rel + (home.alt if m.frame == FRAME_GLOBAL else 0.0)
            p4 = NAN if unset(m.params[3]) else m.params[3]
            m = dataclasses.replace(m, params=(*m.params[:3], p4), x=x, y=y, z=z)
            lat, lon, rel = x, y, z - (home.alt if m.frame == FRAME_GLOBAL else 0.0)
        elif m.command == NAV_TAKEOFF and alt_frame and m.params[1:3] == (0.0, 0.0) and _yaw_unset(m.params[3]):
            alt = m.z - (home.alt if m.frame == FRAME_GLOBAL else 0.0)
            x, y = (home.lat, home.lon) if unset(m.x) and unset(m.y) else (m.x, m.y)
            m = MavItem(NAV_TAKEOFF, FRAME_GLOBAL_RELATIVE_ALT, (0.0, 0.0, 0.0, NAN), x, y, alt, m.autocontinue)
            rel = alt  # a copter climbs where it stands, whatever position the item stores
        elif m.command == NAV_LAND and alt_frame and m.params[1] == 0.0 and all(map(math.isfinite, m.params[:3])):
            # p1 (abort altitude) is a plane's, p4 (yaw) Copter ignores; p2 would be precision landing
            x, y = (0.0, 0.0) if unset(m.x) and unset(m.y) else (m.x, m.y)
            m = MavItem(NAV_LAND, FRAME_GLOBAL_RELATIVE_ALT, (0.0, 0.0, 0.0, NAN), x, y, 0.0, m.autocontinue)
            lat, lon, rel = (lat, lon, 0.0) if (x, y) == (0.0, 0.0) else (x, y, 0.0)
        elif m.command == NAV_RTL and all(map(math.isfinite, m.params)):
            m = MavItem(NAV_RTL, FRAME_MISSION, autocontinue=m.autocontinue)
            lat, lon, rel = home.lat, home.lon, 0.0
        elif m.command == DO_CHANGE_SPEED and m.params[0] in (0.0, 1.0) and m.params[1] > 0:
            m = MavItem(DO_CHANGE_SPEED, FRAME_MISSION, (1.0, m.params[1], -1.0, 0.0), autocontinue=m.autocontinue)
        elif m.command in _MOVES and alt_frame and not (unset(m.x) and unset(m.y)):
            lat, lon = m.x, m.y
            if not unset(m.z):
                rel = m.z - (home.alt if m.frame == FRAME_GLOBAL else 0.0)
        out.append(m)
    return out


def _yaw_unset(p4: float) -> bool:
    return math.isnan(p4) or unset(p4)


def _real(v: float) -> float:
    return -0.0 if unset(v) else v


def keep_zeros(m: MavItem) -> MavItem:
    """``m`` with every real zero that :func:`as_ardupilot_flies` would read as "unset" written as ``-0.0``."""
    if m.command in _POSITIONED and m.frame in (FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT):
        x = _real(m.x) if unset(m.x) and unset(m.y) else m.x
        return dataclasses.replace(m, params=(*m.params[:3], _real(m.params[3])), x=x, z=_real(m.z))
    if m.command == NAV_TAKEOFF and unset(m.x) and unset(m.y):  # a take-off stored at (0, 0), not "here"
        return dataclasses.replace(m, x=-0.0)
    return m


def keep_home(home: GeoPoint) -> tuple[float, float]:
    """Home's latitude/longitude as written: a real (0, 0) as (-0.0, 0.0), since +0, +0 is "no home"."""
    return (-0.0, home.lon) if unset(home.lat) and unset(home.lon) else (home.lat, home.lon)
