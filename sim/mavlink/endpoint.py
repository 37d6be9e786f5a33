"""MavlinkEndpoint: the vehicle's links, serviced by the sim loop: incoming messages to the dispatcher, telemetry out.

The sim loop calls :meth:`MavlinkEndpoint.service_sim` at 50 Hz of sim time (handle what arrived, send
events and what is due) and :meth:`~MavlinkEndpoint.service_wall` on the wall clock (HEARTBEAT at 1 Hz,
mission-item re-requests).  What the endpoint reads: the autopilot (its VehicleStatus and outbox, its
parameters and missions; commands go through its methods) and the :class:`~sim.mavlink.telemetry.Snapshot`
its source (the simulator) takes of the estimate, the truth, the GPS receiver and the battery.
"""

from __future__ import annotations

import select
import struct
import time

from pymavlink.dialects.v20 import common as M

from flights.common.frames import ned_to_geodetic
from sim.autopilot import PX4_MODES, FlightMode
from sim.mavlink import commands, mission_protocol, parameters
from sim.mavlink import telemetry as tm
from sim.mavlink.dispatch import Dispatcher
from sim.mavlink.flavours import FLAVOURS
from sim.mavlink.link import API_RATES, GCS_RATES, Link
from sim.mavlink.transports import SerialTransport, TcpServerTransport, UdpTransport

_AUTO_MAIN_MODE = 4  # PX4's main mode AUTO (HOLD, MISSION, RTL, LAND, TAKEOFF are its sub modes)


def _heartbeat_message(ep, lk, msg) -> None:
    if msg.type == M.MAV_TYPE_GCS:
        ep.last_gcs_heartbeat = time.monotonic()


def _timesync(ep, lk, msg) -> None:
    if msg.tc1 == 0:  # a request (tc1 0): answer with our (sim) clock
        lk.send(M.MAVLink_timesync_message(ep.source.time_ns, msg.ts1))


DISPATCHER = Dispatcher(
    messages={
        "HEARTBEAT": _heartbeat_message,
        "TIMESYNC": _timesync,
        **parameters.MESSAGES,
        **mission_protocol.MESSAGES,
        **commands.MESSAGES,
    },
    commands=commands.COMMANDS,
)


class MavlinkEndpoint:
    """The links of one vehicle (``autopilot``); ``source`` (the simulator) has ``time_ns``, ``time_s`` and
    ``telemetry_snapshot()``."""

    def __init__(
        self,
        autopilot,
        source,
        bind: str,
        api_port: int | None,
        gcs_port: int | None,
        serial: str | None = None,
        baud: int = 921600,
        tcp_port: int | None = None,
        flavour: str = "px4",
        signing_key: bytes | None = None,
        estimator_origin_ned: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ):
        self.ap = autopilot
        self.source = source
        self.flavour = FLAVOURS[flavour]
        self.guided = False  # ArduPilot: GUIDED was asked for (shown while holding, taking off or following targets)
        self.auto_waiting = False  # ArduPilot: AUTO asked for on the ground; the mission waits for MISSION_START
        self.status = autopilot.status  # read it, drain its outbox; commands go through self.ap
        self.links: list[Link] = []
        key = signing_key
        if api_port is not None:
            self.links.append(Link("api", UdpTransport(bind, api_port), API_RATES, key, 0))
        if gcs_port is not None:
            self.links.append(Link("gcs", UdpTransport(bind, gcs_port), GCS_RATES, key, 1))
        # a companion computer's serial line and a TCP client get the API's (onboard) rates
        if serial is not None:
            self.links.append(Link("serial", SerialTransport(serial, baud), API_RATES, key, 2))
        if tcp_port is not None:
            self.links.append(Link("tcp", TcpServerTransport(bind, tcp_port), API_RATES, key, 3))
        self.dispatcher = DISPATCHER
        self.drop_incoming = False  # the link-loss fault
        self.last_gcs_heartbeat: float | None = None
        self._next_heartbeat = 0.0
        self._last_heartbeat_fields = None
        self._last_mission_current = None
        self.geodetic = tm.GeodeticOfNed(autopilot.origin)
        # The local frame of LOCAL_POSITION_NED / ODOMETRY / HOME_POSITION / position targets has its origin
        # here, in the sim's home frame: a real PX4 sets it at the first GPS fix, wherever that was.
        self.origin_ned = tuple(float(c) for c in estimator_origin_ned)
        self.origin_geodetic = tuple(float(c) for c in ned_to_geodetic(*self.origin_ned, autopilot.origin))
        self._snapshot: tm.Snapshot | None = None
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
            mission_protocol.retry(lk, now)

    def service_sim(self) -> None:
        """50 Hz of sim time: handle what arrived, then send what is due."""
        for lk in self.links:
            for msg in lk.receive():
                if self.drop_incoming:
                    continue
                self.received += 1
                try:
                    self.dispatcher.handle(self, lk, msg)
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
            events.append(M.MAVLink_mission_item_reached_message(st.reached.pop(0) + self.home_offset))
        mc = self.ap.mission_current()
        if mc != self._last_mission_current:
            self._last_mission_current = mc
            events.append(self.message(M.MAVLINK_MSG_ID_MISSION_CURRENT))
        if st.take_home_changed():
            events.append(self.message(M.MAVLINK_MSG_ID_HOME_POSITION))
        t = self.source.time_s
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
                        msg = cache[mid] = self.message(mid)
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

    # --- what the handlers and builders share ----------------------------------------------

    @property
    def home_offset(self) -> int:
        """1 where mission item 0 is home (ArduPilot): the autopilot's item k is item k + 1 on the wire."""
        return 1 if self.flavour.home_item else 0

    def snapshot(self) -> tm.Snapshot:
        """The source's snapshot, taken once per sim time (the state only changes between ticks)."""
        t = self.source.time_ns
        if self._snapshot is None or self._snapshot.t_ns != t:
            self._snapshot = self.source.telemetry_snapshot()
        return self._snapshot

    def message(self, mid: int):
        """Telemetry message ``mid`` as of now, or None for one we do not send."""
        st, ap = self.status, self.ap
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            return self._heartbeat()
        if mid == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return tm.extended_sys_state(st)
        if mid == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            return tm.mission_current(*ap.mission_current(), self.home_offset)
        if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return tm.autopilot_version(self.flavour)
        if mid not in _BUILDERS:
            return None
        s = self.snapshot()
        return _BUILDERS[mid](self, s, s.estimate)

    # --- HEARTBEAT ----------------------------------------------------------------------

    def _heartbeat(self):
        base, custom, status = self._last_heartbeat_fields = self._heartbeat_fields()
        return tm.heartbeat(self.flavour.autopilot, base, custom, status)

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
        if main == _AUTO_MAIN_MODE:
            base |= M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        else:
            base |= M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
        if not st.armed:
            status = M.MAV_STATE_STANDBY
        elif st.gcs_lost or not st.gps_valid or st.failed_motors or st.battery_level:
            status = M.MAV_STATE_CRITICAL
        else:
            status = M.MAV_STATE_ACTIVE
        return base, custom, status


# message id -> builder(endpoint, snapshot, estimate) for the messages built from the snapshot
_BUILDERS = {
    M.MAVLINK_MSG_ID_ATTITUDE: lambda ep, s, est: tm.attitude(s.t_ns, est),
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: lambda ep, s, est: tm.attitude_quaternion(s.t_ns, est),
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: lambda ep, s, est: tm.global_position_int(
        s.t_ns, est, ep.ap.height(), ep.geodetic
    ),
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: lambda ep, s, est: tm.local_position_ned(s.t_ns, est, ep.origin_ned),
    M.MAVLINK_MSG_ID_ODOMETRY: lambda ep, s, est: tm.odometry(s.t_ns, est, ep.origin_ned),
    M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: lambda ep, s, est: tm.hil_state_quaternion(s.t_ns, s.truth),
    M.MAVLINK_MSG_ID_GPS_RAW_INT: lambda ep, s, est: tm.gps_raw_int(s.t_ns, s.gps, ep.geodetic),
    M.MAVLINK_MSG_ID_SYS_STATUS: lambda ep, s, est: tm.sys_status(
        ep.status, est, s.battery, not ep.status.armed and bool(ep.ap.arming_check())
    ),
    M.MAVLINK_MSG_ID_BATTERY_STATUS: lambda ep, s, est: tm.battery_status(s.battery, ep.ap.params),
    M.MAVLINK_MSG_ID_HOME_POSITION: lambda ep, s, est: tm.home_position(s.t_ns, ep.status, ep.origin_ned),
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: lambda ep, s, est: tm.gps_global_origin(s.t_ns, ep.origin_geodetic),
    M.MAVLINK_MSG_ID_VFR_HUD: lambda ep, s, est: tm.vfr_hud(ep.status, est, ep.ap.height(), s.throttle),
}
