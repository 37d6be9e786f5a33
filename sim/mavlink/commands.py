"""What the vehicle does for each MAV_CMD it knows (arm, takeoff, land, RTL, modes, message requests...), and for
SET_MODE and SET_POSITION_TARGET_LOCAL_NED.

Each command handler returns the COMMAND_ACK's MAV_RESULT: ACCEPTED or DENIED as the autopilot decides,
UNSUPPORTED for a request it cannot mean.  Commands go through the autopilot's own methods; what the
flavour changes (ArduCopter's GUIDED, AUTO waiting on the ground for MISSION_START, takeoff altitude above
home) is decided here with the endpoint's flavour.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as M

from sim.autopilot import RELATIVE_ALT_FRAMES, FlightMode
from sim.autopilot.items import MISSION_ITEMS
from sim.mavlink.dispatch import Command
from sim.mavlink.link import API_RATES, GCS_RATES, ON_REQUEST

FORCE_MAGIC = 21196  # ARM_DISARM param2: arm/disarm whatever the checks say


def _verdict(ok_reason: tuple[bool, str]) -> int:
    return M.MAV_RESULT_ACCEPTED if ok_reason[0] else M.MAV_RESULT_DENIED


def request_mode(ep, mode: FlightMode, guided: bool) -> tuple[bool, str]:
    """A mode request as the flavour means it (ArduCopter: GUIDED holds; AUTO on the ground waits)."""
    st, ap = ep.status, ep.ap
    if ep.flavour.auto_waits_for_start and mode is FlightMode.MISSION and not st.in_air:
        if not ap.missions[MISSION_ITEMS]:
            return False, "no mission"
        ok, why = ap.set_mode(FlightMode.HOLD)  # on the ground: idle until MISSION_START
        ep.guided, ep.auto_waiting = False, ok
        return ok, why
    ok, why = ap.set_mode(mode)
    if ok:
        ep.guided, ep.auto_waiting = guided, False
    return ok, why


def arm_disarm(ep, lk, c: Command) -> int:
    p = c.params
    force = abs(p[1] - FORCE_MAGIC) < 0.5
    if p[0] == 1:
        return _verdict(ep.ap.arm(force))
    if p[0] == 0:
        return _verdict(ep.ap.disarm(force))
    return M.MAV_RESULT_DENIED


def takeoff(ep, lk, c: Command) -> int:
    alt, st = c.params[6], ep.status
    if math.isinf(alt) or (ep.flavour.takeoff_needs_guided and not (ep.guided and st.armed)):
        return M.MAV_RESULT_DENIED  # ArduCopter takes off in GUIDED, armed, only
    return _verdict(ep.ap.takeoff(ep.flavour.takeoff_alt_amsl(float(alt), st.home.alt)))


def set_mode(ep, lk, c: Command) -> int:
    base, main, sub = int(c.params[0]), c.params[1], c.params[2]
    mode, guided = (None, False)
    if base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not (math.isnan(main) or math.isnan(sub)):
        mode, guided = ep.flavour.requested_mode(main, sub)
    return M.MAV_RESULT_UNSUPPORTED if mode is None else _verdict(request_mode(ep, mode, guided))


def reposition(ep, lk, c: Command) -> int:
    lat, lon = c.latlon(4), c.latlon(5)
    if (not math.isnan(lat) and not -90 <= lat <= 90) or (not math.isnan(lon) and not -180 <= lon <= 180):
        return M.MAV_RESULT_DENIED
    alt = float(c.params[6])
    if c.frame in RELATIVE_ALT_FRAMES and not math.isnan(alt):
        alt += ep.status.home.alt
    return _verdict(ep.ap.reposition(lat, lon, alt, float(c.params[0]), float(c.params[3])))


def mission_start(ep, lk, c: Command) -> int:
    first = 0 if math.isnan(c.params[0]) else max(int(c.params[0]) - ep.home_offset, 0)
    if ep.flavour.auto_waits_for_start and first == 0:
        first = ep.ap.mission_seq  # ArduCopter: 0 starts from the current item
    ep.auto_waiting = False
    return _verdict(ep.ap.start_mission(first))


def flight_termination(ep, lk, c: Command) -> int:
    return _verdict(ep.ap.disarm(force=True)) if c.params[0] > 0.5 else M.MAV_RESULT_ACCEPTED


def set_home(ep, lk, c: Command) -> int:
    if c.params[0] != 1:
        return M.MAV_RESULT_UNSUPPORTED  # only "here": a given location is not supported
    ep.ap.set_home_here()
    return M.MAV_RESULT_ACCEPTED


def request_message(ep, lk, c: Command) -> int:
    mid = -1 if math.isnan(c.params[0]) else int(c.params[0])
    if mid not in API_RATES and mid not in ON_REQUEST:
        return M.MAV_RESULT_UNSUPPORTED
    c.then = mid
    return M.MAV_RESULT_ACCEPTED


def _send_after(mid: int):
    def handler(ep, lk, c: Command) -> int:
        c.then = mid
        return M.MAV_RESULT_ACCEPTED

    return handler


def set_message_interval(ep, lk, c: Command) -> int:
    mid, us = (-1 if math.isnan(c.params[0]) else int(c.params[0])), c.params[1]
    if mid not in API_RATES:
        return M.MAV_RESULT_UNSUPPORTED
    if math.isnan(us):
        return M.MAV_RESULT_DENIED
    if us == -1:
        lk.intervals[mid] = 0.0
    elif us == 0:  # back to the default (the serial and TCP links, which start at the API's, get the GCS's)
        lk.intervals[mid] = 1.0 / (API_RATES if lk.name == "api" else GCS_RATES)[mid]
    elif us > 0:
        lk.intervals[mid] = max(us * 1e-6, 0.004)
        lk.next_due[mid] = 0.0
    else:
        return M.MAV_RESULT_DENIED
    return M.MAV_RESULT_ACCEPTED


def get_message_interval(ep, lk, c: Command) -> int:
    mid = -1 if math.isnan(c.params[0]) else int(c.params[0])
    if mid not in lk.intervals:
        return M.MAV_RESULT_UNSUPPORTED
    iv = lk.intervals[mid]
    lk.send(M.MAVLink_message_interval_message(mid, int(iv * 1e6) if iv > 0 else -1))
    return M.MAV_RESULT_ACCEPTED


COMMANDS = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: arm_disarm,
    M.MAV_CMD_NAV_TAKEOFF: takeoff,
    M.MAV_CMD_NAV_LAND: lambda ep, lk, c: _verdict(ep.ap.land()),
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda ep, lk, c: _verdict(ep.ap.rtl()),
    M.MAV_CMD_NAV_LOITER_UNLIM: lambda ep, lk, c: _verdict(ep.ap.set_mode("HOLD")),
    M.MAV_CMD_DO_SET_MODE: set_mode,
    M.MAV_CMD_DO_REPOSITION: reposition,
    M.MAV_CMD_MISSION_START: mission_start,
    M.MAV_CMD_DO_CHANGE_SPEED: lambda ep, lk, c: _verdict(ep.ap.change_speed(float(c.params[1]))),
    M.MAV_CMD_DO_PAUSE_CONTINUE: lambda ep, lk, c: _verdict(
        request_mode(ep, FlightMode.HOLD if c.params[0] == 0 else FlightMode.MISSION, False)
    ),
    M.MAV_CMD_DO_FLIGHTTERMINATION: flight_termination,
    M.MAV_CMD_DO_SET_HOME: set_home,
    M.MAV_CMD_REQUEST_MESSAGE: request_message,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _send_after(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
    M.MAV_CMD_GET_HOME_POSITION: _send_after(M.MAVLINK_MSG_ID_HOME_POSITION),
    M.MAV_CMD_SET_MESSAGE_INTERVAL: set_message_interval,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: get_message_interval,
}


# --- messages that steer without a COMMAND_LONG -------------------------------------------


def set_mode_message(ep, lk, msg) -> None:
    """SET_MODE, the older way (pymavlink's set_mode for ArduPilot sends it); it has no ACK."""
    if msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        mode, guided = ep.flavour.decode_set_mode(msg.custom_mode)
        if mode is not None:
            request_mode(ep, mode, guided)


def position_target(ep, lk, msg) -> None:
    """SET_POSITION_TARGET_LOCAL_NED: an offboard setpoint (ArduCopter GUIDED: a position target is flown to)."""
    if msg.coordinate_frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED):
        return
    tm = msg.type_mask
    pos = None if tm & 0b111 == 0b111 else (msg.x, msg.y, msg.z)
    vel = None if tm & 0b111000 == 0b111000 else (msg.vx, msg.vy, msg.vz)
    if pos is not None and not all(math.isfinite(c) for c in pos):
        return
    if vel is not None and not all(math.isfinite(c) for c in vel):
        return
    if pos is not None and msg.coordinate_frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
        p = ep.snapshot().estimate.p
        pos = (p[0] + pos[0], p[1] + pos[1], p[2] + pos[2])
    elif pos is not None:  # the estimator's local frame -> the sim's home frame
        o = ep.origin_ned
        pos = (pos[0] + o[0], pos[1] + o[1], pos[2] + o[2])
    yaw = msg.yaw if not tm & 1024 and math.isfinite(msg.yaw) else math.nan
    st, ap = ep.status, ep.ap
    if ep.guided and st.armed and st.in_air and pos is not None and vel is None:
        # ArduCopter's GUIDED flies to a position target and holds it (no stream needed, it never goes stale)
        lat, lon, alt = ep.geodetic(*pos)
        ap.reposition(lat, lon, alt, math.nan, math.degrees(yaw) if math.isfinite(yaw) else math.nan)
        return
    ap.offboard_setpoint(pos, vel, yaw)
    if ep.guided and st.armed and st.in_air and st.mode is FlightMode.HOLD:
        ap.set_mode(FlightMode.OFFBOARD)  # a velocity target: followed at once, as a stream


MESSAGES = {"SET_MODE": set_mode_message, "SET_POSITION_TARGET_LOCAL_NED": position_target}
