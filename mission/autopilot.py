"""The MAVSDK (>= 4) driver: connect to any MAVLink autopilot, upload a Route, fly it, stream telemetry.

::

    ap = await Autopilot.connect("udpin://127.0.0.1:14540", timeout_s=10)
    await ap.wait_healthy(30)          # GPS fix, local position, home
    await ap.upload(route)             # mission + fence + rally (MissionRaw)
    await ap.arm(); await ap.start()
    async for p in ap.progress(): ...  # current/total, distance to next; ends when the mission is done
    await ap.wait_landed(120); await ap.close()

Choices:

* The mission goes up through **MissionRaw** with exactly the MAVLink items
  of :func:`mission.mavlink.to_mavlink` — the same items our ``.plan`` holds
  and MAVSDK's own ``.plan`` importer reads back — rather than through the
  Mission plugin, which re-expands items its own way.
* Telemetry samples are stamped with the host monotonic clock **on MAVSDK's
  callback thread**, as they arrive (not when the event loop gets round to
  them); where the MAVLink message has a vehicle time (ODOMETRY ``time_usec``,
  ATTITUDE_QUATERNION timestamp) it is kept as ``t_vehicle_ns``.  In
  simulation the vehicle clock is the flight clock.
* Positions are local NED **at the flight's home** (:meth:`Autopilot.use_home_frame`):
  ODOMETRY's position is relative to the estimator's origin (PX4 sets it at the
  first GPS fix, home at arming: they differ by however far the vehicle was
  carried), so each pose is moved by one constant, the origin's position in the
  home frame, from GPS_GLOBAL_ORIGIN (or, for an autopilot that does not answer,
  from HOME_POSITION, whose geodetic and local coordinates name the same point).
  The arming-time estimate never enters: shifting by HOME_POSITION's local
  position alone would add the estimate's error at arming to every later pose.
* ``abort()`` cancels any transfer and switches to HOLD (brake and hover);
  nothing here ever cuts the motors.
* Every failure ends in a :class:`UserError` naming the URL and what to do.
"""

from __future__ import annotations

import asyncio
import collections
import dataclasses
import math
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink_common

from flights.common.errors import UserError
from flights.common.frames import GeoPoint, geodetic_to_ned, ned_to_geodetic, quat_rotate
from mission.mavlink import (
    FENCE,
    FRAME_GLOBAL,
    LATLON_FRAMES,
    MISSION,
    NAV_WAYPOINT,
    RALLY,
    MavItem,
    fence_from_mavlink,
    fence_to_mavlink,
    from_mavlink,
    rally_from_mavlink,
    rally_to_mavlink,
    to_mavlink_indexed,
)
from mission.route import Route
from mission.spec import Geofence

MAV_CMD_DO_JUMP, MAV_CMD_MISSION_START = mavlink_common.MAV_CMD_DO_JUMP, mavlink_common.MAV_CMD_MISSION_START

# ---------------------------------------------------------------------------
# Typed telemetry samples
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class PoseSample:
    """Vehicle pose: local NED metres at home, quaternion (w, x, y, z) NED<-body FRD, NED velocity m/s.

    "Home" is the one :meth:`Autopilot.use_home_frame` was given (until then: the estimator's origin).
    """

    t_host_ns: int
    t_vehicle_ns: int | None
    position_ned: tuple[float, float, float]
    q_ned_body: tuple[float, float, float, float]
    velocity_ned: tuple[float, float, float]


@dataclass(frozen=True)
class PositionSample:
    """Global position (GLOBAL_POSITION_INT): degrees, metres AMSL and metres above home."""

    t_host_ns: int
    lat: float
    lon: float
    alt_amsl: float
    alt_rel: float


@dataclass(frozen=True)
class AttitudeSample:
    t_host_ns: int
    t_vehicle_ns: int | None
    q_ned_body: tuple[float, float, float, float]


@dataclass(frozen=True)
class VelocitySample:
    t_host_ns: int
    velocity_ned: tuple[float, float, float]


@dataclass(frozen=True)
class GpsSample:
    t_host_ns: int
    num_satellites: int
    fix_type: int  # 0 no GPS, 1 no fix, 2 2-D, 3 3-D, 4 DGPS, 5 RTK float, 6 RTK fixed


@dataclass(frozen=True)
class BatterySample:
    t_host_ns: int
    voltage_v: float
    remaining: float  # 0..1 (NaN if unknown)
    current_a: float


@dataclass(frozen=True)
class ModeSample:
    t_host_ns: int
    mode: str  # MAVSDK's flight mode name: HOLD, MISSION, RETURN_TO_LAUNCH, LAND, TAKEOFF, ...


@dataclass(frozen=True)
class FlagSample:
    """A yes/no state (armed, in air)."""

    t_host_ns: int
    value: bool


@dataclass(frozen=True)
class StatusTextSample:
    """A STATUSTEXT from the autopilot: its severity (MAVSDK's name: INFO, WARNING, CRITICAL, ...) and text."""

    t_host_ns: int
    severity: str
    text: str

    @property
    def is_warning(self) -> bool:
        """WARNING or worse (MAV_SEVERITY <= 4): what a pilot must see."""
        return self.severity in ("WARNING", "ERROR", "CRITICAL", "ALERT", "EMERGENCY")


@dataclass(frozen=True)
class HealthSample:
    t_host_ns: int
    global_position_ok: bool
    local_position_ok: bool
    home_position_ok: bool
    armable: bool


@dataclass(frozen=True)
class Progress:
    """Mission progress: MAVLink item ``current`` of ``total``, the route item it belongs to, metres to it."""

    t_host_ns: int
    current: int
    total: int
    route_index: int | None
    distance_to_next_m: float | None

    @property
    def finished(self) -> bool:
        return self.total > 0 and self.current >= self.total


def _finite(*v: float) -> bool:
    return all(isinstance(x, (int, float)) and math.isfinite(x) for x in v)


async def _subscribe(plugin, name: str, convert: Callable, maxsize: int = 1000) -> AsyncIterator:
    """``plugin.subscribe_<name>`` as an async iterator of ``convert(t_ns, data)`` (None results are skipped).

    MAVSDK calls back on its own thread; each sample is stamped there with the host monotonic clock, then
    handed to the event loop.  A consumer slower than the stream gets the newest ``maxsize`` samples, not an
    unbounded backlog (``maxsize=0``: keep every sample).
    """
    loop = asyncio.get_running_loop()
    queue: asyncio.Queue = asyncio.Queue(maxsize=maxsize)

    def put(item):
        if queue.full():
            queue.get_nowait()
        queue.put_nowait(item)

    def callback(data, _user_data=None):
        t = time.monotonic_ns()
        try:
            loop.call_soon_threadsafe(put, (t, data))
        except RuntimeError:  # the loop has closed
            pass

    handle = getattr(plugin, f"subscribe_{name}")(callback)
    try:
        while True:
            t, data = await queue.get()
            sample = convert(t, data)
            if sample is not None:
                yield sample
    finally:
        getattr(plugin, f"unsubscribe_{name}")(handle)


class Telemetry:
    """Async iterators of typed samples, each stamped on arrival with the host monotonic clock."""

    def __init__(self, raw_system):
        from mavsdk.plugins.telemetry import Telemetry as TelemetryPlugin

        # MAVSDK's synchronous plugin: its callbacks run on MAVSDK's thread, where each sample is stamped
        # on arrival before it is handed to the event loop (the asyncio wrapper stamps nothing and queues
        # without bound).
        self._plugin = TelemetryPlugin(raw_system)
        # The estimator origin's position in the home frame: added to every ODOMETRY position.
        self.origin_in_home = np.zeros(3)

    def _stream(self, name: str, convert: Callable) -> AsyncIterator:
        return _subscribe(self._plugin, name, convert)

    async def gps_global_origin(self):
        """GPS_GLOBAL_ORIGIN (MAVSDK asks the autopilot for it); raises MavsdkError if it does not answer."""
        return await asyncio.to_thread(self._plugin.get_gps_global_origin)

    def destroy(self) -> None:
        self._plugin.destroy()

    def odometry(self) -> AsyncIterator[PoseSample]:
        """ODOMETRY: pose and velocity, with the vehicle's ``time_usec``."""

        def convert(t, o):
            q = (o.q.w, o.q.x, o.q.y, o.q.z)
            p = o.position_body
            v = o.velocity_body
            if not _finite(*q, p.x_m, p.y_m, p.z_m):
                return None
            vel = np.array([v.x_m_s, v.y_m_s, v.z_m_s])
            # MAVLink ODOMETRY velocity is in child_frame_id: body axes unless it names a local NED frame.
            if int(o.child_frame_id) not in (1, 16, 18):
                vel = quat_rotate(q, vel)
            pos = np.array([p.x_m, p.y_m, p.z_m]) + self.origin_in_home
            t_vehicle = int(o.time_usec) * 1000 if o.time_usec else None
            return PoseSample(t, t_vehicle, tuple(map(float, pos)), tuple(map(float, q)), tuple(map(float, vel)))

        return self._stream("odometry", convert)

    def position(self) -> AsyncIterator[PositionSample]:
        def convert(t, p):
            if not _finite(p.latitude_deg, p.longitude_deg):
                return None
            return PositionSample(t, p.latitude_deg, p.longitude_deg, p.absolute_altitude_m, p.relative_altitude_m)

        return self._stream("position", convert)

    def attitude(self) -> AsyncIterator[AttitudeSample]:
        def convert(t, q):
            if not _finite(q.w, q.x, q.y, q.z):
                return None
            return AttitudeSample(t, int(q.timestamp_us) * 1000 if q.timestamp_us else None, (q.w, q.x, q.y, q.z))

        return self._stream("attitude_quaternion", convert)

    def velocity(self) -> AsyncIterator[VelocitySample]:
        return self._stream("velocity_ned", lambda t, v: VelocitySample(t, (v.north_m_s, v.east_m_s, v.down_m_s)))

    def gps(self) -> AsyncIterator[GpsSample]:
        return self._stream("gps_info", lambda t, g: GpsSample(t, int(g.num_satellites), int(g.fix_type)))

    def battery(self) -> AsyncIterator[BatterySample]:
        def convert(t, b):
            rem = b.remaining_percent / 100.0 if _finite(b.remaining_percent) else math.nan
            return BatterySample(t, b.voltage_v, rem, b.current_battery_a)

        return self._stream("battery", convert)

    def flight_mode(self) -> AsyncIterator[ModeSample]:
        return self._stream("flight_mode", lambda t, m: ModeSample(t, getattr(m, "name", str(m))))

    def armed(self) -> AsyncIterator[FlagSample]:
        return self._stream("armed", lambda t, a: FlagSample(t, bool(a)))

    def in_air(self) -> AsyncIterator[FlagSample]:
        return self._stream("in_air", lambda t, a: FlagSample(t, bool(a)))

    def status_text(self) -> AsyncIterator[StatusTextSample]:
        """STATUSTEXT: what the autopilot says ("Arming denied: ...", "Mission finished, loitering")."""
        return self._stream(
            "status_text", lambda t, s: StatusTextSample(t, getattr(s.type, "name", str(s.type)), str(s.text))
        )

    def health(self) -> AsyncIterator[HealthSample]:
        def convert(t, h):
            return HealthSample(t, h.is_global_position_ok, h.is_local_position_ok, h.is_home_position_ok, h.is_armable)

        return self._stream("health", convert)

    def home(self) -> AsyncIterator:
        return self._stream("home", lambda t, h: h)


_LOGS_ROUTED = False


def _route_mavsdk_logs() -> None:
    """Send MAVSDK's own log lines to Python logging (logger ``mavsdk``) instead of stdout."""
    global _LOGS_ROUTED
    if _LOGS_ROUTED:
        return
    import logging

    from mavsdk.logging import LogLevel, log_subscribe

    log = logging.getLogger("mavsdk")
    levels = {LogLevel.DEBUG: logging.DEBUG, LogLevel.INFO: logging.DEBUG, LogLevel.WARN: logging.WARNING}

    def handler(level, message, file, line):
        log.log(levels.get(level, logging.ERROR), "%s", message)
        return True

    log_subscribe(handler)
    _LOGS_ROUTED = True


def _jump_shift(m: MavItem, by: int) -> MavItem:
    """A DO_JUMP's target item renumbered by ``by`` (ArduPilot counts its home item 0)."""
    if m.command != MAV_CMD_DO_JUMP:
        return m
    return dataclasses.replace(m, params=(m.params[0] + by, *m.params[1:]))


def _to_raw(items: list[MavItem], mission_type: int):
    from mavsdk.plugins.mission_raw import MissionItem

    out = []
    for seq, m in enumerate(items):
        x, y = m.int_xy()
        out.append(
            MissionItem(
                seq=seq,
                frame=m.frame,
                command=m.command,
                current=1 if seq == 0 else 0,
                autocontinue=int(m.autocontinue),
                param1=float(m.params[0]),
                param2=float(m.params[1]),
                param3=float(m.params[2]),
                param4=float(m.params[3]),
                x=x,
                y=y,
                z=float(m.z),
                mission_type=mission_type,
            )
        )
    return out


def raw_mission_items(route: Route):
    """The MAVSDK MissionRaw items :meth:`Autopilot.upload` sends for a route (mission type 0)."""
    return _to_raw([m for _, m in to_mavlink_indexed(route.items, route.home)], MISSION)


def _from_raw(raw) -> list[MavItem]:
    out = []
    for r in raw:
        scale = 1e-7 if r.frame in LATLON_FRAMES else 1.0
        out.append(
            MavItem(
                r.command,
                r.frame,
                (float(r.param1), float(r.param2), float(r.param3), float(r.param4)),
                r.x * scale,
                r.y * scale,
                float(r.z),
                bool(r.autocontinue),
                r.mission_type,
            )
        )
    return out


HOME_MISMATCH_WARN_M = 100.0


async def _first_autopilot(mavsdk, timeout_s: float):
    """MAVSDK's first autopilot within ``timeout_s`` (None if none), waited for without holding a thread."""
    loop = asyncio.get_running_loop()
    found = loop.create_future()

    def on_result(raw):  # on MAVSDK's thread
        loop.call_soon_threadsafe(lambda: found.done() or found.set_result(raw))

    handle = mavsdk.first_autopilot_async(timeout_s, on_result)
    try:
        return await found
    finally:
        mavsdk.cancel_first_autopilot(handle)


class Autopilot:
    """One connected MAVLink autopilot (see the module docstring)."""

    def __init__(self, url: str, mavsdk, raw_system):
        from mavsdk.asyncio import System
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.plugins.mission_raw import MissionRaw

        self.url = url
        self._mavsdk = mavsdk
        # The asyncio System over the same vehicle, for MAVSDK's asyncio plugins (ours and a user's: Offboard, ...)
        self.system = System(raw_system)
        # MissionRaw synchronous: its progress callbacks are stamped on MAVSDK's thread like telemetry;
        # its blocking calls run in a worker thread (what the asyncio wrapper does too).
        self._mission = MissionRaw(raw_system)
        self._action = ActionAsync(self.system)
        self.telemetry = Telemetry(raw_system)
        self._route: Route | None = None
        self._index: list[tuple[int, MavItem]] = []
        self._home_task: asyncio.Task | None = None
        self._home: GeoPoint | None = None
        self._origin_from_home: tuple[GeoPoint, np.ndarray] | None = None  # HOME_POSITION: (geodetic, local)
        self._text_task: asyncio.Task | None = None
        # the autopilot's recent STATUSTEXTs: a refused command is explained by the last warning among them
        self.status_texts: collections.deque[StatusTextSample] = collections.deque(maxlen=50)
        # "px4" or "ardupilot", from the heartbeat (set by connect): mission item 0 and mission start differ
        self.flavour = "px4"
        self._direct = None  # MAVSDK's MavlinkDirect, for the one command ArduPilot needs that MAVSDK does not send

    # -- connection ------------------------------------------------------

    @classmethod
    async def connect(cls, url: str, timeout_s: float = 10.0) -> Autopilot:
        """Open ``url`` (udpin://, udpout://, tcpin://, tcpout://, serial://) and wait for an autopilot's heartbeat.

        A serial port is read first (:func:`mission.links.probe_serial`), so a port that is missing, silent or at
        the wrong baud rate is said as such within ``timeout_s``, not as a bare "no heartbeat".
        """
        from mavsdk import ComponentType, Configuration, ForwardingOption, Mavsdk

        from mission.links import parse_url, probe_serial

        link = parse_url(url)
        if link.is_serial:
            await asyncio.to_thread(probe_serial, link, timeout_s)
        _route_mavsdk_logs()
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        mavsdk = Mavsdk(cfg)
        try:
            await asyncio.to_thread(mavsdk.add_any_connection_with_handle_and_forwarding, url, ForwardingOption.OFF)
        except Exception as exc:  # MAVSDK raises a bare error for a URL it cannot open
            mavsdk.destroy()
            raise UserError(
                f"cannot open {url} ({exc}) — use udpin://HOST:PORT, udpout://HOST:PORT, tcpout://HOST:PORT "
                "or serial:///dev/ttyUSB0:57600, and check the port is free"
            ) from None
        raw = await _first_autopilot(mavsdk, timeout_s)
        if raw is None:
            mavsdk.destroy()
            raise UserError(f"no heartbeat on {url} after {timeout_s:g} s — is the vehicle or `uavdepth sim` running?")
        ap = cls(url, mavsdk, raw)
        from mavsdk.autopilot import Autopilot as AutopilotType

        kind = raw.autopilot_type()
        ap.flavour = "ardupilot" if kind == AutopilotType.ARDUPILOT else "px4"
        ap._home_task = asyncio.create_task(ap._follow_home())
        ap._text_task = asyncio.create_task(ap._keep_status_texts())
        return ap

    async def _keep_status_texts(self) -> None:
        async for s in self.telemetry.status_text():
            self.status_texts.append(s)

    def warnings_since(self, t_host_ns: int) -> list[StatusTextSample]:
        """The autopilot's warnings (WARNING or worse) that arrived after ``t_host_ns`` (host monotonic clock)."""
        return [s for s in self.status_texts if s.t_host_ns >= t_host_ns and s.is_warning]

    def said_since(self, t_host_ns: int) -> str:
        """Those warnings as one quoted list for a message (``"Arming denied: motor failure"``), "" if none."""
        return "; ".join(dict.fromkeys(f'"{s.text}"' for s in self.warnings_since(t_host_ns)))

    async def _follow_home(self) -> None:
        async for h in self.telemetry.home():
            if _finite(h.latitude_deg, h.longitude_deg, h.absolute_altitude_m):
                self._home = GeoPoint(h.latitude_deg, h.longitude_deg, h.absolute_altitude_m)
                if _finite(h.local_north_m, h.local_east_m, h.local_down_m):
                    # one point in both frames: where the estimator's origin is, whatever the estimate's error
                    local = np.array([h.local_north_m, h.local_east_m, h.local_down_m])
                    self._origin_from_home = (self._home, local)

    async def estimator_origin(self, timeout_s: float = 5.0) -> GeoPoint | None:
        """Where the autopilot's local frame has its (0, 0, 0): GPS_GLOBAL_ORIGIN, else derived from HOME_POSITION.

        None when the autopilot says neither within ``timeout_s`` (no GPS fix yet).
        """
        from mavsdk.asyncio import MavsdkError

        try:
            o = await asyncio.wait_for(self.telemetry.gps_global_origin(), timeout_s)
            if _finite(o.latitude_deg, o.longitude_deg, o.altitude_m) and (o.latitude_deg or o.longitude_deg):
                return GeoPoint(o.latitude_deg, o.longitude_deg, o.altitude_m)
        except (MavsdkError, asyncio.TimeoutError):
            pass  # not every autopilot answers the request: HOME_POSITION says it too
        deadline = time.monotonic() + timeout_s
        while self._origin_from_home is None and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        if self._origin_from_home is None:
            return None
        home, local = self._origin_from_home
        lat, lon, alt = ned_to_geodetic(*(-local), home)
        return GeoPoint(float(lat), float(lon), float(alt))

    async def use_home_frame(self, home: GeoPoint, timeout_s: float = 5.0) -> np.ndarray | None:
        """From now on, odometry positions are local NED at ``home``; returns the estimator origin there.

        The shift is one constant (the origin's position in the home frame), so poses keep the
        estimator's own smoothness; None (poses left in the estimator's frame) when the autopilot
        does not say where its origin is.
        """
        origin = await self.estimator_origin(timeout_s)
        if origin is None:
            return None
        offset = geodetic_to_ned(origin.lat, origin.lon, origin.alt, home)
        self.telemetry.origin_in_home = offset
        return offset

    async def close(self) -> None:
        """Stop every subscription and release MAVSDK (the vehicle keeps flying whatever it was doing)."""
        for task in (self._home_task, self._text_task):
            if task is not None:
                task.cancel()
                try:
                    await task
                except (asyncio.CancelledError, Exception):
                    pass
        self._home_task = self._text_task = None
        for plugin in (self._mission, self._action, self.telemetry, self._direct):
            try:
                if plugin is not None:
                    plugin.destroy()
            except Exception:
                pass
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None

    async def __aenter__(self) -> Autopilot:
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()

    async def _call(self, what: str, make, timeout_s: float = 30.0, hint: str = "", retries: int = 1):
        """Run ``make()`` (a coroutine factory) with a timeout; retry on TIMEOUT/BUSY; failures -> UserError."""
        from mavsdk.asyncio import MavsdkError

        t_start = time.monotonic_ns()
        for attempt in range(retries + 1):
            try:
                return await asyncio.wait_for(make(), timeout_s)
            except asyncio.TimeoutError:
                if attempt == retries:
                    raise UserError(
                        f"{self.url}: no answer to {what} after {timeout_s:g} s"
                        f"{f' ({retries + 1} tries)' if retries else ''} — is the link still up?"
                    ) from None
            except MavsdkError as exc:
                result = getattr(getattr(exc, "result", None), "name", None) or str(exc)
                if result in ("TIMEOUT", "BUSY") and attempt < retries:
                    await asyncio.sleep(0.5)
                    continue
                said = await self._reason_said(t_start)
                if said:  # the autopilot's own words ("Arming denied: motor failure") beat our generic hint
                    raise UserError(f"{self.url}: {what} failed: {result} — the autopilot says: {said}") from None
                raise UserError(f"{self.url}: {what} failed: {result}{' — ' + hint if hint else ''}") from None

    async def _reason_said(self, t_start_ns: int, wait_s: float = 1.0) -> str:
        """The warnings the autopilot sent since ``t_start_ns``, joined; waits up to ``wait_s`` for one, since
        PX4 may send its STATUSTEXT just after the COMMAND_ACK that refused."""
        deadline = time.monotonic() + wait_s
        while not self.warnings_since(t_start_ns) and time.monotonic() < deadline and self._text_task is not None:
            await asyncio.sleep(0.05)
        return self.said_since(t_start_ns)

    # -- state -------------------------------------------------------------

    async def wait_healthy(self, timeout_s: float = 30.0) -> HealthSample:
        """Wait until the vehicle has a global position (GPS fix), a local position and a home position."""
        last: HealthSample | None = None

        async def wait():
            nonlocal last
            async for h in self.telemetry.health():
                last = h
                if h.global_position_ok and h.local_position_ok and h.home_position_ok:
                    return h

        try:
            return await asyncio.wait_for(wait(), timeout_s)
        except asyncio.TimeoutError:
            if last is None:
                missing = "no health report (SYS_STATUS) at all"
            else:
                names = {
                    "global_position_ok": "GPS fix",
                    "local_position_ok": "local position",
                    "home_position_ok": "home",
                }
                missing = "no " + ", no ".join(n for k, n in names.items() if not getattr(last, k))
            raise UserError(
                f"{self.url}: vehicle not ready after {timeout_s:g} s: {missing} — wait for GPS or check the vehicle"
            ) from None

    async def home(self, timeout_s: float = 10.0) -> GeoPoint:
        """The vehicle's home position."""
        deadline = time.monotonic() + timeout_s
        while self._home is None:
            if time.monotonic() > deadline:
                raise UserError(f"{self.url}: the vehicle sent no home position in {timeout_s:g} s")
            await asyncio.sleep(0.05)
        return self._home

    # -- mission transfer --------------------------------------------------

    async def upload(self, route: Route, fence: bool = True, rally: bool = True, timeout_s: float = 60.0) -> None:
        """Upload the route's MAVLink items, then its geofence and rally points (when it has any).

        Altitudes go up relative to the *vehicle's* home; a route planned for a
        home far from it is logged as a warning (logger ``mission``).
        """
        if self._home is not None:
            off = geodetic_to_ned(route.home.lat, route.home.lon, route.home.alt, self._home)
            if np.hypot(off[0], off[1]) > HOME_MISMATCH_WARN_M or abs(off[2]) > HOME_MISMATCH_WARN_M:
                import logging

                logging.getLogger("mission").warning(
                    "%s: the route was planned for a home %.0f m from the vehicle's (%.0f m higher or lower); "
                    "relative altitudes are flown above the vehicle's home",
                    self.url,
                    float(np.hypot(off[0], off[1])),
                    abs(float(off[2])),
                )
        self._index = to_mavlink_indexed(route.items, route.home)
        if self.flavour == "ardupilot":  # item 0 is home: ArduPilot overwrites it and flies from item 1
            home = MavItem(NAV_WAYPOINT, FRAME_GLOBAL, x=route.home.lat, y=route.home.lon, z=route.home.alt)
            self._index = [(None, home)] + [(i, _jump_shift(m, +1)) for i, m in self._index]
        items = _to_raw([m for _, m in self._index], MISSION)
        await self._call(
            "mission upload",
            lambda: asyncio.to_thread(self._mission.upload_mission, items),
            timeout_s,
            "check the items are supported by the autopilot",
        )
        if fence and (route.geofence.polygons or route.geofence.circles):
            await self._call(
                "geofence upload",
                lambda: asyncio.to_thread(
                    self._mission.upload_geofence, _to_raw(fence_to_mavlink(route.geofence), FENCE)
                ),
                timeout_s,
            )
        if rally and route.rally:
            await self._call(
                "rally point upload",
                lambda: asyncio.to_thread(
                    self._mission.upload_rally_points, _to_raw(rally_to_mavlink(route.rally), RALLY)
                ),
                timeout_s,
            )
        self._route = route

    async def download(self, fence: bool = True, rally: bool = True, timeout_s: float = 60.0) -> Route:
        """The mission (and fence and rally points, where the vehicle has them) on the vehicle, as a Route."""
        from mavsdk.asyncio import MavsdkError

        raw = await self._call("mission download", lambda: asyncio.to_thread(self._mission.download_mission), timeout_s)
        home = await self.home()
        mav_items = self._without_home_item(_from_raw(raw))
        polygons, circles, points = (), (), ()
        if fence:
            try:
                polygons, circles = fence_from_mavlink(
                    _from_raw(await asyncio.wait_for(asyncio.to_thread(self._mission.download_geofence), timeout_s))
                )
            except (MavsdkError, asyncio.TimeoutError):
                pass  # a vehicle without fence support: the route just has none
        if rally:
            try:
                points = rally_from_mavlink(
                    _from_raw(await asyncio.wait_for(asyncio.to_thread(self._mission.download_rallypoints), timeout_s))
                )
            except (MavsdkError, asyncio.TimeoutError):
                pass
        try:
            items = from_mavlink(mav_items, home)
            fence_ = Geofence(polygons=polygons, circles=circles)
            return Route(home, tuple(items), geofence=fence_, rally=points, name="downloaded")
        except ValueError as exc:  # e.g. a NaN position: never shown or saved as a route (mission.route_checks)
            raise UserError(f"{self.url}: the vehicle's mission is not a route that can be flown: {exc}") from None

    # -- flying ------------------------------------------------------------

    async def arm(self) -> None:
        await self._call(
            "arm",
            lambda: self._action.arm(),
            10.0,
            "is the vehicle healthy (GPS, home) and in a mode that allows arming?",
        )

    async def disarm(self) -> None:
        await self._call("disarm", lambda: self._action.disarm(), 10.0)

    async def start(self) -> None:
        """Start (or continue) the uploaded mission: PX4's AUTO.MISSION; ArduPilot's AUTO, then
        MAV_CMD_MISSION_START, without which ArduCopter armed on the ground in AUTO waits for a throttle raise."""
        await self._call(
            "mission start",
            lambda: asyncio.to_thread(self._mission.start_mission),
            10.0,
            "is a mission uploaded and the vehicle armed?",
        )
        if self.flavour == "ardupilot":
            await self._command_long("mission start", MAV_CMD_MISSION_START, 0.0, 0.0)

    async def _command_long(self, what: str, command: int, *params: float) -> None:
        """A COMMAND_LONG through MAVSDK's MavlinkDirect, its COMMAND_ACK checked like any other call."""
        import json

        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        from mavsdk.plugins.mavlink_direct import MavlinkMessage

        if self._direct is None:
            self._direct = MavlinkDirectAsync(self.system)
        p = list(params) + [0.0] * (7 - len(params))
        sysid = await self.system.get_system_id()
        fields = {"target_system": sysid, "target_component": 1, "command": command,
                  "confirmation": 0, **{f"param{i + 1}": v for i, v in enumerate(p)}}  # fmt: skip
        msg = MavlinkMessage("COMMAND_LONG", 0, 0, fields["target_system"], 1, json.dumps(fields))
        t0 = time.monotonic_ns()
        ack = await self._call(what, lambda: self._direct.send_command(msg), 10.0)
        result = json.loads(ack.fields_json or "{}").get("result") if ack is not None else None
        if result != 0:
            said = await self._reason_said(t0)
            raise UserError(f"{self.url}: {what} failed: MAV_RESULT {result}"
                            + (f" — the autopilot says: {said}" if said else ""))  # fmt: skip

    async def pause(self) -> None:
        """Hold position (AUTO.LOITER); :meth:`resume` continues from the current item."""
        await self._call("mission pause", lambda: asyncio.to_thread(self._mission.pause_mission), 10.0)

    async def resume(self) -> None:
        await self.start()

    async def rtl(self) -> None:
        await self._call("return to launch", lambda: self._action.return_to_launch(), 10.0)

    async def land(self) -> None:
        await self._call("land", lambda: self._action.land(), 10.0)

    async def abort(self) -> None:
        """Cancel any transfer and brake to a hover (HOLD). Never cuts the motors."""
        for cancel in (self._mission.cancel_mission_upload, self._mission.cancel_mission_download):
            try:
                await asyncio.wait_for(asyncio.to_thread(cancel), 2.0)
            except Exception:
                pass
        await self._call("hold (abort)", lambda: self._action.hold(), 10.0)

    async def progress(self) -> AsyncIterator[Progress]:
        """Mission progress until the last item is reached; distance to the current item from the live position."""
        position: PositionSample | None = None

        async def follow():
            nonlocal position
            async for p in self.telemetry.position():
                position = p

        if not self._index:
            # Not uploaded by this connection: MAVSDK does not know the item count then (its progress
            # reports total 0), so read the mission back to know where it ends and where its items are.
            await self._learn_mission()
        task = asyncio.create_task(follow())
        # every progress report is kept (maxsize=0): a skipped one could be the last
        stream = _subscribe(self._mission, "mission_progress", lambda t, p: (t, p), maxsize=0)
        try:
            async for t, p in stream:
                current, total = int(p.current), max(int(p.total), len(self._index))
                route_index, dist = None, None
                if 0 <= current < len(self._index):
                    route_index, m = self._index[current]
                    if position is not None and m.frame in LATLON_FRAMES and (m.x or m.y):
                        target = geodetic_to_ned(
                            m.x, m.y, position.alt_amsl, GeoPoint(position.lat, position.lon, position.alt_amsl)
                        )
                        dist = float(np.hypot(target[0], target[1]))
                prog = Progress(t, current, total, route_index, dist)
                yield prog
                if prog.finished:
                    return
        finally:
            await stream.aclose()  # unsubscribes now, not when the generator is collected
            task.cancel()
            try:
                await task
            except (asyncio.CancelledError, Exception):
                pass

    @property
    def mission_items(self) -> list[MavItem]:
        """The MAVLink items of the mission last uploaded (or read back by :meth:`progress`)."""
        return [m for _, m in self._index]

    async def _learn_mission(self) -> None:
        raw = await self._call("mission download", lambda: asyncio.to_thread(self._mission.download_mission), 60.0)
        everything = _from_raw(raw)
        mav = self._without_home_item(everything)
        home_items = everything[: len(everything) - len(mav)]  # ArduPilot's item 0, kept for the wire numbering
        flown = everything[len(home_items) :]  # as on the wire (the progress messages' items)
        home = self._home or GeoPoint(0.0, 0.0, 0.0)
        indexed = to_mavlink_indexed(from_mavlink(mav, home), home)
        if len(indexed) == len(mav):
            route_indices = [i for i, _ in indexed]
        else:  # a mission we would write differently: keep its items, without route indices
            route_indices = [None] * len(flown)
        self._index = [(None, m) for m in home_items] + list(zip(route_indices, flown))

    def _without_home_item(self, items: list[MavItem]) -> list[MavItem]:
        """The items flown: ArduPilot's item 0 is home, and its DO_JUMP targets count it."""
        if self.flavour != "ardupilot" or not items:
            return items
        return [_jump_shift(m, -1) for m in items[1:]]

    async def armed_in_air(self) -> AsyncIterator[tuple[bool, bool]]:
        """Yields (armed, in air) once both are known, and again each time either changes."""
        state: dict[str, bool | None] = {"armed": None, "in_air": None}
        changed = asyncio.Event()

        async def watch(name, stream):
            async for s in stream:
                if state[name] != s.value:
                    state[name] = s.value
                    changed.set()

        tasks = [
            asyncio.create_task(watch("armed", self.telemetry.armed())),
            asyncio.create_task(watch("in_air", self.telemetry.in_air())),
        ]
        try:
            while True:
                await changed.wait()
                changed.clear()
                if None not in state.values():
                    yield bool(state["armed"]), bool(state["in_air"])
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

    async def wait_landed(self, timeout_s: float = 120.0) -> None:
        """Wait until the vehicle reports it is on the ground (and not in air)."""

        async def wait():
            async for s in self.telemetry.in_air():
                if not s.value:
                    return

        try:
            await asyncio.wait_for(wait(), timeout_s)
        except asyncio.TimeoutError:
            raise UserError(f"{self.url}: the vehicle did not land within {timeout_s:g} s") from None
