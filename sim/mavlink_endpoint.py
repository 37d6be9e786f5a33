"""The vehicle's MAVLink 2 endpoint, speaking like PX4 SITL (pymavlink's common dialect).

Two UDP links, as PX4 SITL has: "API" (default 14540, for MAVSDK/offboard
code) and "GCS" (default 14550, for QGroundControl).  Each link binds an
ephemeral port on ``bind`` and sends to ``bind:port`` (PX4's ``udpout``);
clients listen there (``udpin://127.0.0.1:14540``) and reply to the source
address.  Optionally a serial line (a pseudo-terminal or a tty device: a
flight controller's TELEM port, for hardware-in-the-loop) and a TCP server
(ArduPilot SITL's 5760), both at the API's rates; the transports are in
:mod:`sim.links`.  Sysid 1 (MAV_SYS_ID), compid 1 (autopilot).  What changes
when it speaks as ArduCopter (modes, mission item 0 = home, parameter names)
is in :mod:`sim.flavours`.

Timing: HEARTBEAT at 1 Hz of *wall* time (MAVSDK drops a link after 3 s of
wall time without one, whatever the sim speed); every other stream runs on
sim time at PX4-like rates (:data:`API_RATES`, :data:`GCS_RATES`; changeable
with SET_MESSAGE_INTERVAL), and every ``time_boot_ms``/``time_usec`` is sim
time since sim start, so companion code can align telemetry with camera
frames stamped on the same clock.  Pose messages carry the *estimate*;
HIL_STATE_QUATERNION carries truth.

Robustness: every incoming datagram is parsed in robust mode and handled
inside ``try``; an unknown command gets COMMAND_ACK UNSUPPORTED, bad
parameters DENIED, a bad mission item a MISSION_ACK with the MAV_MISSION
error naming the field; nothing raises into the sim loop.

Parameters: INT32 values travel bytewise in the float field (PX4's
encoding, announced with MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE); a
PARAM_SET whose bytewise reading is not a valid value is tried as a C cast,
so pymavlink scripts that send ``2.0`` for an INT32 work too.
"""

from __future__ import annotations

import dataclasses
import math
import os
import select
import struct
import time

import numpy as np

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from flights.common.frames import geodetic_to_ned, ned_to_geodetic  # noqa: E402
from sim.autopilot import (  # noqa: E402
    FENCE_COMMANDS,
    GLOBAL_FRAMES,
    MISSION_COMMANDS,
    MISSION_FRAMES,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_UNLIM,
    NAV_SPLINE_WAYPOINT,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    PX4_MODES,
    RALLY_COMMANDS,
    RELATIVE_FRAMES,
    FlightMode,
    MissionItem,
)
from sim.flavours import FLAVOURS  # noqa: E402
from sim.links import SerialTransport, TcpServerTransport, UdpTransport  # noqa: E402
from sim.params import DEFS  # noqa: E402

M = mavlink
SYSID, COMPID = 1, 1
FORCE_MAGIC = 21196
MAX_MISSION_ITEMS = 2000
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
ON_REQUEST = {M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, M.MAVLINK_MSG_ID_HEARTBEAT}


class GeodeticOfNed:
    """NED -> WGS84 as the exact inverse of ``frames.geodetic_to_ned``, by Newton steps from the last answer.

    pymap3d's direct ned2geodetic iterates on the ellipsoid and costs ~250 us a call; the forward
    conversion costs ~40 us.  Telemetry asks 10-15 times a sim second for a point near the last one, so
    one or two forward evaluations (with the Jacobian taken once at the origin) reach the same answer to
    0.1 mm; if they do not, it falls back to ``frames.ned_to_geodetic``.
    """

    def __init__(self, origin):
        self.origin = origin
        d = 1e-6
        base = geodetic_to_ned(origin.lat, origin.lon, origin.alt, origin)
        cols = [
            (geodetic_to_ned(origin.lat + d, origin.lon, origin.alt, origin) - base) / d,
            (geodetic_to_ned(origin.lat, origin.lon + d, origin.alt, origin) - base) / d,
            geodetic_to_ned(origin.lat, origin.lon, origin.alt + 1.0, origin) - base,
        ]
        self.j_inv = np.linalg.inv(np.array(cols).T)
        self.last = np.array([origin.lat, origin.lon, origin.alt])

    def __call__(self, north: float, east: float, down: float) -> tuple[float, float, float]:
        target = np.array([north, east, down])
        x = self.last
        for _ in range(4):
            r = target - geodetic_to_ned(x[0], x[1], x[2], self.origin)
            if abs(r).max() < 1e-4:
                self.last = x
                return float(x[0]), float(x[1]), float(x[2])
            x = x + self.j_inv @ r
        x = ned_to_geodetic(north, east, down, self.origin)
        self.last = np.asarray(x, dtype=float)
        return float(x[0]), float(x[1]), float(x[2])


class _Link:
    """One MAVLink link over a byte transport (:mod:`sim.links`): a parser, its own stream intervals and
    mission-transfer state."""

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
        self.upload: dict | None = None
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


class MavlinkEndpoint:
    def __init__(
        self,
        sim,
        bind: str,
        api_port: int | None,
        gcs_port: int | None,
        serial: str | None = None,
        baud: int = 921600,
        tcp_port: int | None = None,
        flavour: str = "px4",
        signing_key: bytes | None = None,
    ):
        self.sim = sim
        self.flavour = FLAVOURS[flavour]
        self.guided = False  # ArduPilot: GUIDED was asked for (shown while holding, taking off or following targets)
        self.auto_waiting = False  # ArduPilot: AUTO asked for on the ground; the mission waits for MISSION_START
        self.ap = sim.autopilot
        self.status = sim.autopilot.status  # read it, drain its outbox; commands go through self.ap
        self.links: list[_Link] = []
        key = signing_key
        if api_port is not None:
            self.links.append(_Link("api", UdpTransport(bind, api_port), API_RATES, key, 0))
        if gcs_port is not None:
            self.links.append(_Link("gcs", UdpTransport(bind, gcs_port), GCS_RATES, key, 1))
        # a companion computer's serial line and a TCP client get the API's (onboard) rates
        if serial is not None:
            self.links.append(_Link("serial", SerialTransport(serial, baud), API_RATES, key, 2))
        if tcp_port is not None:
            self.links.append(_Link("tcp", TcpServerTransport(bind, tcp_port), API_RATES, key, 3))
        self.drop_incoming = False  # the link-loss fault
        self.last_gcs_heartbeat: float | None = None
        self._next_heartbeat = 0.0
        self._last_heartbeat_fields = None
        self._last_mission_current = None
        self._geodetic = GeodeticOfNed(self.ap.origin)
        self.received = 0
        self.errors = 0

    # --- called by the sim loop ------------------------------------------------------

    def wait(self, timeout: float) -> None:
        """Sleep until a datagram arrives or ``timeout`` seconds pass (the loop's idle wait)."""
        if timeout <= 0:
            return
        try:
            select.select([fd for lk in self.links for fd in lk.transport.filenos()], [], [], timeout)
        except (OSError, ValueError):
            time.sleep(timeout)

    def service_wall(self) -> None:
        now = time.monotonic()
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + 1.0
            hb = self._heartbeat()
            for lk in self.links:
                lk.send(hb)
        for lk in self.links:
            up = lk.upload
            if up and now - up["last"] > 0.5:  # re-request a lost item; give up after 5 tries
                if up["tries"] >= 5:
                    lk.send(
                        M.MAVLink_mission_ack_message(
                            up["sys"], up["comp"], M.MAV_MISSION_OPERATION_CANCELLED, up["type"]
                        )
                    )
                    lk.upload = None
                else:
                    up["tries"] += 1
                    self._request_item(lk, up)

    def service_sim(self) -> None:
        """50 Hz of sim time: handle what arrived, then send what is due."""
        for lk in self.links:
            for msg in lk.receive():
                if self.drop_incoming:
                    continue
                self.received += 1
                try:
                    self._handle(lk, msg)
                except Exception:  # noqa: BLE001 - a bad message must not stop the vehicle
                    self.errors += 1
        st = self.status
        events = []
        # A mode, arming or status change is told at once, not at the next 1 Hz beat: at --speed 10 a mode
        # that lasts 5 s of sim time would otherwise never reach MAVSDK's flight_mode stream.
        if self._heartbeat_fields() != self._last_heartbeat_fields:
            events.append(self._heartbeat())
        while st.statustext:
            sev, text = st.statustext.pop(0)
            events.append(M.MAVLink_statustext_message(sev, self.flavour.text(text).encode()[:50], 0, 0))
        while st.reached:
            events.append(M.MAVLink_mission_item_reached_message(st.reached.pop(0) + self._home_offset))
        mc = self._mission_current_key()
        if mc != self._last_mission_current:
            self._last_mission_current = mc
            events.append(self._message(M.MAVLINK_MSG_ID_MISSION_CURRENT))
        if st.take_home_changed():
            events.append(self._message(M.MAVLINK_MSG_ID_HOME_POSITION))
        t = self.sim.time_s
        cache: dict = {}
        for lk in self.links:
            for ev in events:
                lk.send(ev)
            for mid, interval in lk.intervals.items():
                if interval <= 0 or t < lk.next_due[mid]:
                    continue
                nxt = lk.next_due[mid] + interval
                lk.next_due[mid] = nxt if nxt > t else t + interval
                msg = cache.get(mid)
                if msg is None:
                    try:
                        msg = cache[mid] = self._message(mid)
                    except (ValueError, OverflowError, struct.error):  # a NaN/inf state (a crash): skip, keep beating
                        self.errors += 1
                        msg = None
                if msg is not None:
                    lk.send(msg)

    def gcs_link_lost(self) -> bool:
        if self.last_gcs_heartbeat is None:
            return False  # never had a GCS: nothing to lose (PX4 behaves the same)
        return time.monotonic() - self.last_gcs_heartbeat > self.ap.params["COM_DL_LOSS_T"]

    def close(self) -> None:
        for lk in self.links:
            lk.close()
        self.links = []

    @property
    def local_ports(self) -> dict[str, int]:
        return {lk.name: lk.transport.local_port for lk in self.links if hasattr(lk.transport, "local_port")}

    def link(self, name: str):
        """The transport of link ``name`` ("api", "gcs", "serial", "tcp"), or None."""
        return next((lk.transport for lk in self.links if lk.name == name), None)

    # --- incoming ---------------------------------------------------------------------

    def _handle(self, lk: _Link, msg) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if msg.type == M.MAV_TYPE_GCS:
                self.last_gcs_heartbeat = time.monotonic()
            return
        target = getattr(msg, "target_system", 0)
        if target not in (0, SYSID):
            return
        if kind == "COMMAND_LONG":
            self._command(
                lk,
                msg,
                msg.command,
                [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7],
                False,
            )
        elif kind == "COMMAND_INT":
            params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z]
            self._command(lk, msg, msg.command, params, True, frame=msg.frame)
        elif kind == "PARAM_REQUEST_LIST":
            names = self._param_names()
            for i, name in enumerate(names):
                lk.send(self._param_value(name, i, len(names)))
        elif kind == "PARAM_REQUEST_READ":
            names = self._param_names()
            name = (
                _param_name(msg.param_id)
                if msg.param_index < 0
                else (names[msg.param_index] if msg.param_index < len(names) else None)
            )
            if name in names:
                lk.send(self._param_value(name, names.index(name), len(names)))
        elif kind == "PARAM_SET":
            self._param_set(lk, msg)
        elif kind == "MISSION_COUNT":
            self._mission_count(lk, msg)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._mission_item(lk, msg)
        elif kind in ("MISSION_REQUEST_LIST",):
            mt = msg.mission_type
            if mt not in self.ap.missions:
                lk.send(
                    M.MAVLink_mission_ack_message(
                        msg.get_srcSystem(), msg.get_srcComponent(), M.MAV_MISSION_UNSUPPORTED, mt
                    )
                )
                return
            count = len(self.ap.missions[mt]) + (self._home_offset if mt == 0 else 0)
            lk.send(M.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), count, mt))
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            mt = msg.mission_type
            items = self.ap.missions.get(mt)
            if items is not None and mt == 0 and self._home_offset:
                items = [self._home_item(), *(_shift(it, +1) for it in items)]
            if items is None or not 0 <= msg.seq < len(items):
                lk.send(
                    M.MAVLink_mission_ack_message(
                        msg.get_srcSystem(), msg.get_srcComponent(), M.MAV_MISSION_INVALID_SEQUENCE, mt
                    )
                )
                return
            it = items[msg.seq]
            current = 1 if (mt == 0 and msg.seq == self.ap.mission_seq + self._home_offset) else 0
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
        elif kind == "MISSION_CLEAR_ALL":
            mt = msg.mission_type
            if mt == M.MAV_MISSION_TYPE_ALL:
                for k in list(self.ap.missions):
                    self.ap.set_mission(k, [])
            elif mt in self.ap.missions:
                self.ap.set_mission(mt, [])
            else:
                lk.send(
                    M.MAVLink_mission_ack_message(
                        msg.get_srcSystem(), msg.get_srcComponent(), M.MAV_MISSION_UNSUPPORTED, mt
                    )
                )
                return
            lk.send(
                M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(), M.MAV_MISSION_ACCEPTED, mt)
            )
        elif kind == "MISSION_SET_CURRENT":
            self.ap.set_mission_current(max(msg.seq - self._home_offset, 0))
            lk.send(self._message(M.MAVLINK_MSG_ID_MISSION_CURRENT))
        elif kind == "SET_MODE":  # the older way (pymavlink's set_mode for ArduPilot sends it)
            if msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                mode, guided = self.flavour.decode_set_mode(msg.custom_mode)
                if mode is not None:
                    self._set_mode(mode, guided)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._offboard(msg)
        elif kind == "TIMESYNC":
            if msg.tc1 == 0:
                lk.send(M.MAVLink_timesync_message(self.sim.time_ns, msg.ts1))
        # anything else (MANUAL_CONTROL, SYSTEM_TIME, REQUEST_DATA_STREAM, ...) is ignored, as PX4 mostly does

    @property
    def _home_offset(self) -> int:
        """1 where mission item 0 is home (ArduPilot): the autopilot's item k is item k + 1 on the wire."""
        return 1 if self.flavour.home_item else 0

    def _home_item(self) -> MissionItem:
        """ArduPilot's mission item 0: the current home, absolute altitude."""
        h = self.status.home
        return MissionItem(0, M.MAV_FRAME_GLOBAL, NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                           int(round(h.lat * 1e7)), int(round(h.lon * 1e7)), float(h.alt), 0)  # fmt: skip

    def _set_mode(self, mode: FlightMode, guided: bool) -> tuple[bool, str]:
        """A mode request as the flavour means it (ArduCopter: GUIDED holds; AUTO on the ground waits)."""
        st = self.status
        if self.flavour.auto_waits_for_start and mode is FlightMode.MISSION and not st.in_air:
            if not self.ap.missions[0]:
                return False, "no mission"
            ok, why = self.ap.set_mode(FlightMode.HOLD)  # on the ground: idle until MISSION_START
            self.guided, self.auto_waiting = False, ok
            return ok, why
        ok, why = self.ap.set_mode(mode)
        if ok:
            self.guided, self.auto_waiting = guided, False
        return ok, why

    def _ack(self, lk: _Link, msg, command: int, result: int) -> None:
        lk.send(M.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def _command(self, lk: _Link, msg, cmd: int, p: list, is_int: bool, frame: int = 0) -> None:
        if getattr(msg, "target_component", 0) not in (0, COMPID):
            return
        ap = self.ap
        result = M.MAV_RESULT_ACCEPTED
        after = None

        def verdict(ok_reason):
            ok, _ = ok_reason
            return M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_DENIED

        def latlon(i):  # COMMAND_INT carries degE7 integers; COMMAND_LONG degrees
            v = p[i]
            if is_int:
                return math.nan if v in (0, 0x7FFFFFFF) else v * 1e-7
            return float(v)

        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            force = abs(p[1] - FORCE_MAGIC) < 0.5
            if p[0] == 1:
                result = verdict(ap.arm(force))
            elif p[0] == 0:
                result = verdict(ap.disarm(force))
            else:
                result = M.MAV_RESULT_DENIED
        elif cmd == M.MAV_CMD_NAV_TAKEOFF:
            alt = p[6]
            if math.isinf(alt) or (self.flavour.takeoff_needs_guided and not (self.guided and self.status.armed)):
                result = M.MAV_RESULT_DENIED  # ArduCopter takes off in GUIDED, armed, only
            else:
                result = verdict(ap.takeoff(self.flavour.takeoff_alt_amsl(float(alt), self.status.home.alt)))
        elif cmd == M.MAV_CMD_NAV_LAND:
            result = verdict(ap.land())
        elif cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            result = verdict(ap.rtl())
        elif cmd == M.MAV_CMD_NAV_LOITER_UNLIM:
            result = verdict(ap.set_mode("HOLD"))
        elif cmd == M.MAV_CMD_DO_SET_MODE:
            base, main, sub = int(p[0]), p[1], p[2]
            mode, guided = (None, False)
            if base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not (math.isnan(main) or math.isnan(sub)):
                mode, guided = self.flavour.requested_mode(main, sub)
            result = M.MAV_RESULT_UNSUPPORTED if mode is None else verdict(self._set_mode(mode, guided))
        elif cmd == M.MAV_CMD_DO_REPOSITION:
            lat, lon = latlon(4), latlon(5)
            if (not math.isnan(lat) and not -90 <= lat <= 90) or (not math.isnan(lon) and not -180 <= lon <= 180):
                result = M.MAV_RESULT_DENIED
            else:
                alt = float(p[6])
                if frame in RELATIVE_FRAMES and not math.isnan(alt):
                    alt += self.status.home.alt
                result = verdict(ap.reposition(lat, lon, alt, float(p[0]), float(p[3])))
        elif cmd == M.MAV_CMD_MISSION_START:
            first = 0 if math.isnan(p[0]) else max(int(p[0]) - self._home_offset, 0)
            if self.flavour.auto_waits_for_start and first == 0:
                first = self.ap.mission_seq  # ArduCopter: 0 starts from the current item
            self.auto_waiting = False
            result = verdict(ap.start_mission(first))
        elif cmd == M.MAV_CMD_DO_CHANGE_SPEED:
            result = verdict(ap.change_speed(float(p[1])))
        elif cmd == M.MAV_CMD_DO_PAUSE_CONTINUE:
            result = verdict(self._set_mode(FlightMode.HOLD if p[0] == 0 else FlightMode.MISSION, False))
        elif cmd == M.MAV_CMD_DO_FLIGHTTERMINATION:
            result = verdict(ap.disarm(force=True)) if p[0] > 0.5 else M.MAV_RESULT_ACCEPTED
        elif cmd == M.MAV_CMD_DO_SET_HOME:
            result = M.MAV_RESULT_ACCEPTED if p[0] == 1 else M.MAV_RESULT_UNSUPPORTED
            if p[0] == 1:
                ap.set_home_here()
        elif cmd == M.MAV_CMD_REQUEST_MESSAGE:
            mid = -1 if math.isnan(p[0]) else int(p[0])
            if mid in API_RATES or mid in ON_REQUEST:
                after = mid
            else:
                result = M.MAV_RESULT_UNSUPPORTED
        elif cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            after = M.MAVLINK_MSG_ID_AUTOPILOT_VERSION
        elif cmd == M.MAV_CMD_GET_HOME_POSITION:
            after = M.MAVLINK_MSG_ID_HOME_POSITION
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid, us = (-1 if math.isnan(p[0]) else int(p[0])), p[1]
            if mid not in API_RATES or math.isnan(us):
                result = M.MAV_RESULT_UNSUPPORTED if mid not in API_RATES else M.MAV_RESULT_DENIED
            elif us == -1:
                lk.intervals[mid] = 0.0
            elif us == 0:
                lk.intervals[mid] = 1.0 / (API_RATES if lk.name == "api" else GCS_RATES)[mid]
            elif us > 0:
                lk.intervals[mid] = max(us * 1e-6, 0.004)
                lk.next_due[mid] = 0.0
            else:
                result = M.MAV_RESULT_DENIED
        elif cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = -1 if math.isnan(p[0]) else int(p[0])
            if mid in lk.intervals:
                iv = lk.intervals[mid]
                lk.send(M.MAVLink_message_interval_message(mid, int(iv * 1e6) if iv > 0 else -1))
            else:
                result = M.MAV_RESULT_UNSUPPORTED
        else:
            result = M.MAV_RESULT_UNSUPPORTED
        self._ack(lk, msg, cmd, result)
        if after is not None:
            out = self._message(after)
            if out is not None:
                lk.send(out)

    def _param_names(self) -> list[str]:
        return self.flavour.params(self.ap.params.names())

    def _param_set(self, lk: _Link, msg) -> None:
        name = _param_name(msg.param_id)
        aliases = self.flavour.param_aliases
        if aliases:
            alias = aliases.get(name)
            if alias is None:
                return  # an unknown name: no answer, the client times out (as both autopilots do)
            value = alias.to_px4(msg.param_value)
            if value is not None and math.isfinite(value):
                d = DEFS[alias.px4]
                self.ap.params.set(alias.px4, round(value) if d.kind is int else value)
            names = self._param_names()
            lk.send(self._param_value(name, names.index(name), len(names)))
            return
        d = DEFS.get(name)
        if d is None:
            return  # PX4 stays silent for an unknown name; the client times out
        value = msg.param_value
        if d.kind is int:
            as_int = struct.unpack("<i", struct.pack("<f", value))[0]
            if not self.ap.params.set(name, as_int):
                self.ap.params.set(name, value)  # a C-cast sender
        else:
            self.ap.params.set(name, value)  # out of range / NaN: refused; the reply carries the old value
        names = self.ap.params.names()
        lk.send(self._param_value(name, names.index(name), len(names)))

    def _param_value(self, name: str, index: int, count: int):
        alias = self.flavour.param_aliases.get(name)
        if alias is not None:  # ArduPilot: its name and unit, the value C-cast to float
            v = alias.from_px4(self.ap.params[alias.px4])
            ptype = M.MAV_PARAM_TYPE_INT8 if alias.values else M.MAV_PARAM_TYPE_REAL32
            return M.MAVLink_param_value_message(name.encode(), float(v), ptype, count, index)
        d = DEFS[name]
        v = self.ap.params[name]
        if d.kind is int:
            fv = struct.unpack("<f", struct.pack("<i", int(v)))[0]
            ptype = M.MAV_PARAM_TYPE_INT32
        else:
            fv, ptype = float(v), M.MAV_PARAM_TYPE_REAL32
        return M.MAVLink_param_value_message(name.encode(), fv, ptype, count, index)

    def _offboard(self, msg) -> None:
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
            p = self.ap.est.p
            pos = (p[0] + pos[0], p[1] + pos[1], p[2] + pos[2])
        yaw = msg.yaw if not tm & 1024 and math.isfinite(msg.yaw) else math.nan
        st = self.status
        if self.guided and st.armed and st.in_air and pos is not None and vel is None:
            # ArduCopter's GUIDED flies to a position target and holds it (no stream needed, it never goes stale)
            lat, lon, alt = self._geodetic(*pos)
            self.ap.reposition(lat, lon, alt, math.nan, math.degrees(yaw) if math.isfinite(yaw) else math.nan)
            return
        self.ap.offboard_setpoint(pos, vel, yaw)
        if self.guided and st.armed and st.in_air and st.mode is FlightMode.HOLD:
            self.ap.set_mode(FlightMode.OFFBOARD)  # a velocity target: followed at once, as a stream

    # --- mission upload ------------------------------------------------------------------

    def _mission_count(self, lk: _Link, msg) -> None:
        mt = msg.mission_type
        sys_, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if mt not in self.ap.missions:
            lk.send(M.MAVLink_mission_ack_message(sys_, comp, M.MAV_MISSION_UNSUPPORTED, mt))
            return
        if msg.count > MAX_MISSION_ITEMS:
            lk.send(M.MAVLink_mission_ack_message(sys_, comp, M.MAV_MISSION_NO_SPACE, mt))
            return
        if msg.count == 0:
            self.ap.set_mission(mt, [])
            lk.send(M.MAVLink_mission_ack_message(sys_, comp, M.MAV_MISSION_ACCEPTED, mt))
            return
        lk.upload = {"type": mt, "count": msg.count, "items": [], "sys": sys_, "comp": comp, "tries": 0, "last": 0.0}
        self._request_item(lk, lk.upload)

    def _request_item(self, lk: _Link, up: dict) -> None:
        up["last"] = time.monotonic()
        lk.send(M.MAVLink_mission_request_int_message(up["sys"], up["comp"], len(up["items"]), up["type"]))

    def _mission_item(self, lk: _Link, msg) -> None:
        up = lk.upload
        sys_, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if up is None or msg.mission_type != up["type"]:
            lk.send(M.MAVLink_mission_ack_message(sys_, comp, M.MAV_MISSION_DENIED, msg.mission_type))
            return
        expected = len(up["items"])
        if msg.seq != expected:
            if msg.seq < expected:  # a duplicate: ask again for the one we need
                self._request_item(lk, up)
            else:
                lk.upload = None
                lk.send(M.MAVLink_mission_ack_message(sys_, comp, M.MAV_MISSION_INVALID_SEQUENCE, up["type"]))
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
            lk.send(M.MAVLink_mission_ack_message(sys_, comp, err, up["type"]))
            return
        up["items"].append(item)
        up["tries"] = 0
        if len(up["items"]) < up["count"]:
            self._request_item(lk, up)
            return
        lk.upload = None
        items = up["items"]
        if up["type"] == 0 and self._home_offset:  # ArduPilot: item 0 is home, not flown
            items = [_shift(it, -1) for it in items[1:]]
        self.ap.set_mission(up["type"], items)
        lk.send(M.MAVLink_mission_ack_message(sys_, comp, M.MAV_MISSION_ACCEPTED, up["type"]))

    # --- outgoing ----------------------------------------------------------------------

    def _heartbeat(self):
        base, custom, status = self._last_heartbeat_fields = self._heartbeat_fields()
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_OCTOROTOR, self.flavour.autopilot, base, custom, status, 3)

    def _heartbeat_fields(self) -> tuple[int, int, int]:
        """HEARTBEAT's base_mode, custom_mode (PX4 main/sub mode) and system_status for the autopilot's state."""
        st = self.status
        main, _ = PX4_MODES[st.mode]
        if st.mode not in (FlightMode.HOLD, FlightMode.TAKEOFF, FlightMode.OFFBOARD):
            self.guided = False  # left GUIDED (a failsafe, the end of a takeoff into a mission, ...)
        if st.mode is not FlightMode.HOLD or not st.armed:
            self.auto_waiting = False
        custom = self.flavour.custom_mode(st.mode, self.guided)
        if self.auto_waiting:
            custom = self.flavour.custom_mode(FlightMode.MISSION, False)
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if st.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if main == 4:
            base |= M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        else:
            base |= M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
        if not st.armed:
            status = M.MAV_STATE_STANDBY
        elif st.gcs_lost or not self.ap.est.gps_valid or st.failed_motors or st.battery_level:
            status = M.MAV_STATE_CRITICAL
        else:
            status = M.MAV_STATE_ACTIVE
        return base, custom, status

    def _mission_current_key(self):
        return self.ap.mission_current()

    def _message(self, mid: int):
        sim, ap, st = self.sim, self.ap, self.status
        est = ap.est
        t_ms = sim.time_ns // 1_000_000
        t_us = sim.time_ns // 1000
        if mid == M.MAVLINK_MSG_ID_ATTITUDE:
            r, p, y = est.euler()
            return M.MAVLink_attitude_message(t_ms, r, p, y, *est.rates)
        if mid == M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            return M.MAVLink_attitude_quaternion_message(t_ms, *est.q, *est.rates, [0.0, 0.0, 0.0, 0.0])
        if mid == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon, alt = self._geodetic(est.p[0], est.p[1], est.p[2])
            v = est.v
            hdg = int(round(math.degrees(est.yaw()) % 360 * 100)) % 36000
            return M.MAVLink_global_position_int_message(
                t_ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)), int(round(ap.height() * 1000)),
                _i16(v[0] * 100), _i16(v[1] * 100), _i16(v[2] * 100), hdg,
            )  # fmt: skip
        if mid == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return M.MAVLink_local_position_ned_message(t_ms, *est.p, *est.v)
        if mid == M.MAVLINK_MSG_ID_ODOMETRY:
            vb = est.velocity_body()
            P = est.P
            pose_cov = [math.nan] * 21
            vel_cov = [math.nan] * 21
            for k, i in enumerate((0, 6, 11, 15, 18, 20)):  # the diagonal of the upper triangle, row-major
                pose_cov[i] = float(P[k if k < 3 else k + 3, k if k < 3 else k + 3])
                vel_cov[i] = float(P[3 + k, 3 + k]) if k < 3 else math.nan
            return M.MAVLink_odometry_message(
                t_us, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD, *est.p, list(est.q), float(vb[0]), float(vb[1]), float(vb[2]),
                *est.rates, pose_cov, vel_cov, 0, M.MAV_ESTIMATOR_TYPE_GPS_INS, 100,
            )  # fmt: skip
        if mid == M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION:
            v = sim.vehicle
            lat, lon, alt = v.geodetic()
            vn, ve, vd = v.velocity_ned()
            fx, fy, fz = v.specific_force()
            tas = math.sqrt(vn * vn + ve * ve + vd * vd)
            return M.MAVLink_hil_state_quaternion_message(
                t_us, [float(c) for c in v.quaternion()], *v.rates(), int(round(lat * 1e7)), int(round(lon * 1e7)),
                int(round(alt * 1000)), _i16(vn * 100), _i16(ve * 100), _i16(vd * 100), _u16(tas * 100), _u16(tas * 100),
                _i16(fx / 9.80665 * 1000), _i16(fy / 9.80665 * 1000), _i16(fz / 9.80665 * 1000),
            )  # fmt: skip
        if mid == M.MAVLINK_MSG_ID_GPS_RAW_INT:
            ok = sim.sensors.gps_ok and sim.last_gps is not None
            if ok:
                (gn, ge, gd), (vn, ve, _) = sim.last_gps
                lat, lon, alt = self._geodetic(gn, ge, gd)
            else:
                lat = lon = alt = vn = ve = 0.0
            cog = int(round(math.degrees(math.atan2(ve, vn)) % 360 * 100)) % 36000
            return M.MAVLink_gps_raw_int_message(
                t_us, M.GPS_FIX_TYPE_3D_FIX if ok else M.GPS_FIX_TYPE_NO_FIX, int(round(lat * 1e7)),
                int(round(lon * 1e7)), int(round(alt * 1000)), 80 if ok else 65535, 120 if ok else 65535,
                _u16(math.hypot(vn, ve) * 100), cog, 14 if ok else 0, int(round(alt * 1000)),
                300, 500, 50, 0, 0,
            )  # fmt: skip
        if mid == M.MAVLINK_MSG_ID_SYS_STATUS:
            bits = (
                M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
                | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS
                | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK
                | M.MAV_SYS_STATUS_GEOFENCE
            )  # fmt: skip
            health = bits
            if not (est.initialised and est.gps_valid):
                health &= ~M.MAV_SYS_STATUS_SENSOR_GPS
            if st.failed_motors:
                health &= ~M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            if st.battery_level:
                health &= ~M.MAV_SYS_STATUS_SENSOR_BATTERY
            if st.fence_breached:
                health &= ~M.MAV_SYS_STATUS_GEOFENCE
            if not st.armed and ap.arming_check():
                health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
            b = sim.battery
            return M.MAVLink_sys_status_message(
                bits, bits, health, 200, _u16(b.voltage * 1000), _i16(b.current * 100), int(round(b.remaining * 100)),
                0, 0, 0, 0, 0, 0, 0, 0, 0,
            )  # fmt: skip
        if mid == M.MAVLINK_MSG_ID_BATTERY_STATUS:
            b = sim.battery
            cell = _u16(b.voltage / b.cells * 1000)
            volts = [cell] * min(b.cells, 10) + [65535] * (10 - min(b.cells, 10))
            P = ap.params
            state = (
                M.MAV_BATTERY_CHARGE_STATE_EMERGENCY if b.remaining < P["BAT_EMERGEN_THR"]
                else M.MAV_BATTERY_CHARGE_STATE_CRITICAL if b.remaining < P["BAT_CRIT_THR"]
                else M.MAV_BATTERY_CHARGE_STATE_LOW if b.remaining < P["BAT_LOW_THR"]
                else M.MAV_BATTERY_CHARGE_STATE_OK
            )  # fmt: skip
            left = int(b.remaining * b.capacity_as / max(b.current, 0.1))
            return M.MAVLink_battery_status_message(
                0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, volts, _i16(b.current * 100),
                int(b.consumed_mah), -1, int(round(b.remaining * 100)), left, state, [0, 0, 0, 0], 0, 0,
            )  # fmt: skip
        if mid == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return M.MAVLink_extended_sys_state_message(
                M.MAV_VTOL_STATE_UNDEFINED, st.landed_state if st.armed else M.MAV_LANDED_STATE_ON_GROUND
            )
        if mid == M.MAVLINK_MSG_ID_HOME_POSITION:
            h = st.home
            hn, he, hd = st.home_ned
            return M.MAVLink_home_position_message(
                int(round(h.lat * 1e7)), int(round(h.lon * 1e7)), int(round(h.alt * 1000)), hn, he, hd,
                [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, t_us,
            )  # fmt: skip
        if mid == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            seq, total, state = ap.mission_current()
            off = self._home_offset
            return M.MAVLink_mission_current_message(seq + off, total + off if total else 0, state, 0)
        if mid == M.MAVLINK_MSG_ID_VFR_HUD:
            v = est.v
            gs = math.hypot(v[0], v[1])
            thr = int(min(max(sim.controller.thrust / (8 * sim.vehicle.af.thrust_max), 0), 1) * 100)
            return M.MAVLink_vfr_hud_message(
                gs, gs, int(math.degrees(est.yaw()) % 360), thr, st.home.alt + ap.height(), -v[2]
            )
        if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (
                M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | self.flavour.param_encoding | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
            )  # fmt: skip
            uid = 0x5541564445505448  # "UAVDEPTH"
            return M.MAVLink_autopilot_version_message(
                caps, self.flavour.version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid, [0] * 18
            )
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            return self._heartbeat()
        return None


def _signing_now() -> int:
    """MAVLink 2 signing time: 10 us units since 2015-01-01."""
    return int((max(time.time(), SIGNING_EPOCH) - SIGNING_EPOCH) * 1e5)


def _shift(item: MissionItem, by: int) -> MissionItem:
    """``item`` renumbered by ``by`` (ArduPilot's home item 0 in or out), a DO_JUMP's target with it."""
    jump = item.param1 + by if item.command == M.MAV_CMD_DO_JUMP else item.param1
    return dataclasses.replace(item, seq=item.seq + by, param1=jump)


def validate_item(item: MissionItem) -> int:
    """MAV_MISSION_ACCEPTED or the MAV_MISSION_* error for an uploaded item."""
    mt = item.mission_type
    allowed = {0: MISSION_COMMANDS, 1: FENCE_COMMANDS, 2: RALLY_COMMANDS}[mt]
    if item.command not in allowed:
        return M.MAV_MISSION_UNSUPPORTED
    if item.frame not in MISSION_FRAMES:
        return M.MAV_MISSION_UNSUPPORTED_FRAME
    positional = mt != 0 or item.command in (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LOITER_UNLIM, NAV_SPLINE_WAYPOINT)
    if positional and item.frame not in GLOBAL_FRAMES | RELATIVE_FRAMES:
        return M.MAV_MISSION_UNSUPPORTED_FRAME
    for i, v in enumerate((item.param1, item.param2, item.param3)):
        if math.isinf(v):
            return M.MAV_MISSION_INVALID_PARAM1 + i
    if item.frame != 2 or positional:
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
    if item.command == 5001 or item.command == 5002:
        if not item.param1 >= 3:
            return M.MAV_MISSION_INVALID_PARAM1
    if item.command in (5003, 5004) and not item.param1 > 0:
        return M.MAV_MISSION_INVALID_PARAM1
    if item.command == NAV_TAKEOFF and not (math.isfinite(item.z)):
        return M.MAV_MISSION_INVALID_PARAM7
    return M.MAV_MISSION_ACCEPTED


def _param_name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0].strip()


def _i16(v: float) -> int:
    return int(max(-32768, min(32767, round(v))))


def _u16(v: float) -> int:
    return int(max(0, min(65535, round(v))))
