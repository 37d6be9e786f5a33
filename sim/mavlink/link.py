"""One MAVLink link: its byte transport, parser, stream rates and signing (the rates each kind of link starts with).

A link signs everything it sends when it has a key, and its parser drops what is not signed with that key.
"""

from __future__ import annotations

import hashlib
import struct
import time

from pymavlink.dialects.v20 import common as M

from flights.common.errors import UserError

SYSID, COMPID = 1, 1
SIGNING_EPOCH = 1420070400  # MAVLink 2 signing timestamps count from 2015-01-01 (unix time)

# message id -> default rate (Hz of sim time)
API_RATES = {
    M.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 20.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    M.MAVLINK_MSG_ID_ODOMETRY: 30.0,
    M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: 10.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
}
GCS_RATES = {
    **API_RATES,
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 5.0,
    M.MAVLINK_MSG_ID_ODOMETRY: 5.0,
    M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: 2.0,
}
ON_REQUEST = {
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    M.MAVLINK_MSG_ID_HEARTBEAT,
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
}  # sent only when asked for


def signing_key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte MAVLink 2 signing key for a passphrase: its SHA-256, as MAVProxy's `signing setup` makes it."""
    if not passphrase:
        raise UserError("--signing: give a passphrase (or set UAVDEPTH_MAVLINK_SIGNING)")
    return hashlib.sha256(passphrase.encode()).digest()


class Link:
    """One MAVLink link over a byte transport (:mod:`sim.mavlink.transports`): a parser, its own stream intervals
    and mission-upload state."""

    def __init__(self, name: str, transport, rates: dict, signing_key: bytes | None = None, link_id: int = 0):
        self.name = name
        self.transport = transport
        self.out = M.MAVLink(None, srcSystem=SYSID, srcComponent=COMPID)
        self.parser = M.MAVLink(None, srcSystem=SYSID, srcComponent=COMPID)
        self.parser.robust_parsing = True
        self.signed = signing_key is not None
        if self.signed:  # MAVLink 2 signing: sign all we send, drop what is not signed with the key
            for mav in (self.out, self.parser):
                mav.signing.secret_key = signing_key
                mav.signing.link_id = link_id
                mav.signing.timestamp = _signing_now()
            self.out.signing.sign_outgoing = True
        self.intervals = {mid: 1.0 / hz for mid, hz in rates.items()}
        self.next_due = dict.fromkeys(self.intervals, 0.0)
        self.upload = None  # the mission upload in progress (sim.mavlink.mission_protocol.Upload), or None
        self.sent = 0

    def send(self, msg) -> None:
        if self.signed:
            # pymavlink only counts its timestamp up by one per message; a receiver refuses a stream more than a
            # minute behind its own clock, so keep ours on the wall clock, as an autopilot does
            self.out.signing.timestamp = max(self.out.signing.timestamp, _signing_now())
        try:
            data = msg.pack(self.out)
        except (struct.error, ValueError, OverflowError):  # a field out of its type's range: never stop the loop
            return
        if self.transport.send(data):
            self.sent += 1

    def receive(self) -> list:
        msgs = []
        for data in self.transport.receive():
            try:
                parsed = self.parser.parse_buffer(data) or []
            except Exception:  # noqa: BLE001 - malformed bytes must never reach the sim loop
                self.parser.buf = bytearray()
                self.parser.buf_index = 0
                continue
            msgs.extend(m for m in parsed if m is not None and m.get_type() != "BAD_DATA")
        return msgs

    def close(self) -> None:
        self.transport.close()


def _signing_now() -> int:
    """MAVLink 2 signing time: 10 us units since 2015-01-01."""
    return int((max(time.time(), SIGNING_EPOCH) - SIGNING_EPOCH) * 1e5)
