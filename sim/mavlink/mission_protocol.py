"""The mission protocol: upload (MISSION_COUNT / REQUEST_INT / ITEM_INT / ACK) with item validation, download,
clear and set-current, for the mission, the geofence and the rally points.

An upload is one :class:`Upload` per link: each item is asked for in turn, re-asked after 0.5 s without
an answer and the upload cancelled after 5 tries; a bad item ends it with a MISSION_ACK naming the
MAV_MISSION error.  ArduPilot's mission item 0 is home (:attr:`Flavour.home_item`): uploaded and ignored,
downloaded as the current home, so the autopilot's item k is item k + 1 on the wire.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as M

from sim.autopilot.items import (
    FENCE_CIRCLE_EXCLUSION,
    FENCE_CIRCLE_INCLUSION,
    FENCE_COMMANDS,
    FENCE_POLYGON_EXCLUSION,
    FENCE_POLYGON_INCLUSION,
    KNOWN_FRAMES,
    LATLON_FRAMES,
    MISSION_COMMANDS,
    MISSION_FRAME,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_UNLIM,
    NAV_SPLINE_WAYPOINT,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    RALLY_COMMANDS,
    MissionItem,
)

MAX_MISSION_ITEMS = 2000
RETRY_S, TRIES = 0.5, 5  # an item not answered in RETRY_S is asked for again, at most TRIES times


@dataclass
class Upload:
    """One mission upload in progress on a link."""

    mission_type: int
    count: int
    sys: int  # the uploader's system and component: our MISSION_REQUEST_INT and MISSION_ACK go to them
    comp: int
    items: list[MissionItem] = field(default_factory=list)
    tries: int = 0
    last: float = 0.0  # monotonic time of the last request


def _ack(lk, sys_: int, comp: int, result: int, mission_type: int) -> None:
    lk.send(M.MAVLink_mission_ack_message(sys_, comp, result, mission_type))


def _request_item(lk, up: Upload) -> None:
    up.last = time.monotonic()
    lk.send(M.MAVLink_mission_request_int_message(up.sys, up.comp, len(up.items), up.mission_type))


def retry(lk, now: float) -> None:
    """Re-request a lost item of the link's upload; give up after TRIES (called on the wall clock)."""
    up = lk.upload
    if not up or now - up.last <= RETRY_S:
        return
    if up.tries >= TRIES:
        _ack(lk, up.sys, up.comp, M.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)
        lk.upload = None
    else:
        up.tries += 1
        _request_item(lk, up)


def mission_count(ep, lk, msg) -> None:
    mt = msg.mission_type
    sys_, comp = msg.get_srcSystem(), msg.get_srcComponent()
    if mt not in ep.ap.missions:
        _ack(lk, sys_, comp, M.MAV_MISSION_UNSUPPORTED, mt)
    elif msg.count > MAX_MISSION_ITEMS:
        _ack(lk, sys_, comp, M.MAV_MISSION_NO_SPACE, mt)
    elif msg.count == 0:
        ep.ap.set_mission(mt, [])
        _ack(lk, sys_, comp, M.MAV_MISSION_ACCEPTED, mt)
    else:
        lk.upload = Upload(mt, msg.count, sys_, comp)
        _request_item(lk, lk.upload)


def mission_item(ep, lk, msg) -> None:
    """MISSION_ITEM_INT (or the float MISSION_ITEM): the next item of the upload."""
    up = lk.upload
    sys_, comp = msg.get_srcSystem(), msg.get_srcComponent()
    if up is None or msg.mission_type != up.mission_type:
        _ack(lk, sys_, comp, M.MAV_MISSION_DENIED, msg.mission_type)
        return
    expected = len(up.items)
    if msg.seq != expected:
        if msg.seq < expected:  # a duplicate: ask again for the one we need
            _request_item(lk, up)
        else:
            lk.upload = None
            _ack(lk, sys_, comp, M.MAV_MISSION_INVALID_SEQUENCE, up.mission_type)
        return
    if msg.get_type() == "MISSION_ITEM":  # float lat/lon: store as the int form
        x, y = int(round(msg.x * 1e7)), int(round(msg.y * 1e7))
    else:
        x, y = msg.x, msg.y
    item = MissionItem(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue,
                       msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z, msg.mission_type)  # fmt: skip
    err = validate_item(item)
    if err != M.MAV_MISSION_ACCEPTED:
        lk.upload = None
        _ack(lk, sys_, comp, err, up.mission_type)
        return
    up.items.append(item)
    up.tries = 0
    if len(up.items) < up.count:
        _request_item(lk, up)
        return
    lk.upload = None
    items = up.items
    if up.mission_type == M.MAV_MISSION_TYPE_MISSION and ep.home_offset:  # ArduPilot: item 0 is home, not flown
        items = [shift(it, -1) for it in items[1:]]
    ep.ap.set_mission(up.mission_type, items)
    _ack(lk, sys_, comp, M.MAV_MISSION_ACCEPTED, up.mission_type)


def request_list(ep, lk, msg) -> None:
    """MISSION_REQUEST_LIST: a download starts with our MISSION_COUNT."""
    mt = msg.mission_type
    if mt not in ep.ap.missions:
        _ack(lk, msg.get_srcSystem(), msg.get_srcComponent(), M.MAV_MISSION_UNSUPPORTED, mt)
        return
    count = len(ep.ap.missions[mt]) + (ep.home_offset if mt == M.MAV_MISSION_TYPE_MISSION else 0)
    lk.send(M.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), count, mt))


def request_item(ep, lk, msg) -> None:
    """MISSION_REQUEST_INT (or MISSION_REQUEST): one item of a download, exactly as it was uploaded."""
    mt = msg.mission_type
    items = ep.ap.missions.get(mt)
    if items is not None and mt == M.MAV_MISSION_TYPE_MISSION and ep.home_offset:
        items = [home_item(ep.status.home), *(shift(it, +1) for it in items)]
    if items is None or not 0 <= msg.seq < len(items):
        _ack(lk, msg.get_srcSystem(), msg.get_srcComponent(), M.MAV_MISSION_INVALID_SEQUENCE, mt)
        return
    it = items[msg.seq]
    current = 1 if (mt == M.MAV_MISSION_TYPE_MISSION and msg.seq == ep.ap.mission_seq + ep.home_offset) else 0
    lk.send(
        M.MAVLink_mission_item_int_message(
            msg.get_srcSystem(),
            msg.get_srcComponent(),
            it.seq,
            it.frame,
            it.command,
            current,
            it.autocontinue,
            it.param1,
            it.param2,
            it.param3,
            it.param4,
            it.x,
            it.y,
            it.z,
            mt,
        )  # fmt: skip
    )


def clear_all(ep, lk, msg) -> None:
    mt = msg.mission_type
    if mt == M.MAV_MISSION_TYPE_ALL:
        for k in list(ep.ap.missions):
            ep.ap.set_mission(k, [])
    elif mt in ep.ap.missions:
        ep.ap.set_mission(mt, [])
    else:
        _ack(lk, msg.get_srcSystem(), msg.get_srcComponent(), M.MAV_MISSION_UNSUPPORTED, mt)
        return
    _ack(lk, msg.get_srcSystem(), msg.get_srcComponent(), M.MAV_MISSION_ACCEPTED, mt)


def set_current(ep, lk, msg) -> None:
    ep.ap.set_mission_current(max(msg.seq - ep.home_offset, 0))
    lk.send(ep.message(M.MAVLINK_MSG_ID_MISSION_CURRENT))


MESSAGES = {
    "MISSION_COUNT": mission_count,
    "MISSION_ITEM_INT": mission_item,
    "MISSION_ITEM": mission_item,
    "MISSION_REQUEST_LIST": request_list,
    "MISSION_REQUEST_INT": request_item,
    "MISSION_REQUEST": request_item,
    "MISSION_CLEAR_ALL": clear_all,
    "MISSION_SET_CURRENT": set_current,
}


def home_item(home) -> MissionItem:
    """ArduPilot's mission item 0: the current home, absolute altitude."""
    return MissionItem(0, M.MAV_FRAME_GLOBAL, NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                       int(round(home.lat * 1e7)), int(round(home.lon * 1e7)), float(home.alt), 0)  # fmt: skip


def shift(item: MissionItem, by: int) -> MissionItem:
    """``item`` renumbered by ``by`` (ArduPilot's home item 0 in or out), a DO_JUMP's target with it."""
    jump = item.param1 + by if item.command == M.MAV_CMD_DO_JUMP else item.param1
    return dataclasses.replace(item, seq=item.seq + by, param1=jump)


def validate_item(item: MissionItem) -> int:
    """MAV_MISSION_ACCEPTED or the MAV_MISSION_* error for an uploaded item."""
    mt = item.mission_type
    allowed = {0: MISSION_COMMANDS, 1: FENCE_COMMANDS, 2: RALLY_COMMANDS}[mt]
    if item.command not in allowed:
        return M.MAV_MISSION_UNSUPPORTED
    if item.frame not in KNOWN_FRAMES:
        return M.MAV_MISSION_UNSUPPORTED_FRAME
    positional = mt != 0 or item.command in (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LOITER_UNLIM, NAV_SPLINE_WAYPOINT)
    if positional and item.frame not in LATLON_FRAMES:
        return M.MAV_MISSION_UNSUPPORTED_FRAME
    for i, v in enumerate((item.param1, item.param2, item.param3)):
        if math.isinf(v):
            return M.MAV_MISSION_INVALID_PARAM1 + i
    if item.frame != MISSION_FRAME or positional:
        if not -900_000_000 <= item.x <= 900_000_000:
            return M.MAV_MISSION_INVALID_PARAM5_X
        if not -1_800_000_000 <= item.y <= 1_800_000_000:
            return M.MAV_MISSION_INVALID_PARAM6_Y
        if not math.isfinite(item.z) and item.command not in (NAV_LAND, NAV_TAKEOFF):
            return M.MAV_MISSION_INVALID_PARAM7
        if positional and item.x == 0 and item.y == 0 and mt != 0:
            return M.MAV_MISSION_INVALID_PARAM5_X
    if item.command in (NAV_WAYPOINT, NAV_LOITER_TIME) and (math.isnan(item.param1) or item.param1 < 0):
        return M.MAV_MISSION_INVALID_PARAM1
    if item.command == NAV_WAYPOINT and (math.isnan(item.param2) or item.param2 < 0):
        return M.MAV_MISSION_INVALID_PARAM2
    if item.command in (FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION) and not item.param1 >= 3:
        return M.MAV_MISSION_INVALID_PARAM1  # a polygon's vertex count
    if item.command in (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION) and not item.param1 > 0:
        return M.MAV_MISSION_INVALID_PARAM1  # a circle's radius
    if item.command == NAV_TAKEOFF and not (math.isfinite(item.z)):
        return M.MAV_MISSION_INVALID_PARAM7
    return M.MAV_MISSION_ACCEPTED
