"""Flight logs of other tools, read into a :class:`FlightLog` on the log's own clock.

* **MAVLink telemetry log (.tlog)** — a QGroundControl/MAVProxy tlog is a
  sequence of (8-byte big-endian µs UNIX time, MAVLink packet); read with
  pymavlink.  Poses come from GLOBAL_POSITION_INT (→ local NED at home, home =
  HOME_POSITION if logged, else the first fix) and ATTITUDE; HEARTBEAT gives
  mode/armed, SYS_STATUS/BATTERY_STATUS the battery, MISSION_ITEM_REACHED and
  STATUSTEXT the events.  The flight clock is the log's.
* **PX4 ULog (.ulg)** — read with pyulog: ``vehicle_global_position``,
  ``vehicle_attitude`` (q), ``vehicle_status``, ``battery_status``; the clock
  is the ULog's (µs since boot).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flights.common import frames as fr
from flights.common.errors import UserError


@dataclass
class FlightLog:
    """Telemetry from another tool's log, on that log's clock (ns)."""

    source: str
    start_ns: int
    home: fr.GeoPoint | None = None
    fixes: list[tuple[int, float, float, float]] = field(default_factory=list)  # t, lat, lon, alt AMSL
    attitudes: list[tuple[int, np.ndarray]] = field(default_factory=list)  # t, q NED<-body
    telemetry: list[tuple[int, dict]] = field(default_factory=list)
    events: list[tuple[int, str, str]] = field(default_factory=list)  # t, kind, text


# ---------------------------------------------------------------------------
# Telemetry logs
# ---------------------------------------------------------------------------


def read_tlog(path: str | Path) -> FlightLog:
    import os

    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    path = Path(path)
    if not path.is_file():
        raise UserError(f"--log {path}: no such file")
    try:
        conn = mavutil.mavlink_connection(str(path), dialect="common", notimestamps=False)
    except Exception as exc:
        raise UserError(f"--log {path}: cannot read it as a MAVLink tlog ({exc})") from None
    log: FlightLog | None = None
    last_mode = last_armed = None
    n = 0
    while True:
        try:
            msg = conn.recv_match(blocking=False)
        except Exception as exc:  # a torn tail: keep what was read
            if log is not None:
                log.events.append((log.fixes[-1][0] if log.fixes else log.start_ns, "import", f"log ends damaged: {exc}"))  # fmt: skip
            break
        if msg is None:
            break
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            continue
        n += 1
        t = int(round(msg._timestamp * 1e9))
        if log is None:
            log = FlightLog(str(path), t)
        if mtype == "GLOBAL_POSITION_INT":
            log.fixes.append((t, msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1e3))
            log.telemetry.append((t, {"ground_speed_m_s": math.hypot(msg.vx, msg.vy) / 100.0,
                                      "climb_rate_m_s": -msg.vz / 100.0,
                                      "velocity_ned_m_s": [msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0]}))  # fmt: skip
        elif mtype == "ATTITUDE":
            log.attitudes.append((t, fr.quat_from_euler(msg.roll, msg.pitch, msg.yaw)))
        elif mtype == "HOME_POSITION" and log.home is None:
            log.home = fr.GeoPoint(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1e3)
        elif mtype == "HEARTBEAT" and msg.get_srcComponent() == 1:
            mode = mavutil.mode_string_v10(msg)
            armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if mode != last_mode:
                log.events.append((t, "mode", f"mode {mode}"))
            if armed != last_armed:
                log.events.append((t, "armed" if armed else "disarmed", "armed" if armed else "disarmed"))
            last_mode, last_armed = mode, armed
            log.telemetry.append((t, {"flight_mode": mode, "armed": armed}))
        elif mtype == "SYS_STATUS":
            log.telemetry.append((t, {"battery_voltage_v": msg.voltage_battery / 1000.0,
                                      "battery_remaining": msg.battery_remaining / 100.0 if msg.battery_remaining >= 0 else None}))  # fmt: skip
        elif mtype == "MISSION_ITEM_REACHED":
            log.events.append((t, "item_reached", f"mission item {msg.seq} reached"))
        elif mtype == "STATUSTEXT":
            log.events.append((t, "status", str(msg.text)))
    if log is None or not log.fixes:
        raise UserError(f"--log {path}: no GLOBAL_POSITION_INT messages in {n} read; is it a MAVLink telemetry log?")
    return log


def read_ulog(path: str | Path) -> FlightLog:
    from pyulog import ULog

    path = Path(path)
    if not path.is_file():
        raise UserError(f"--log {path}: no such file")
    try:
        ulog = ULog(str(path), ["vehicle_global_position", "vehicle_attitude", "vehicle_status", "battery_status", "home_position"])  # fmt: skip
    except Exception as exc:
        raise UserError(f"--log {path}: cannot read it as a PX4 ULog ({exc})") from None
    data = {d.name: d.data for d in ulog.data_list}
    if "vehicle_global_position" not in data:
        raise UserError(f"--log {path}: no vehicle_global_position topic; was it logged with the default profile?")
    log = FlightLog(str(path), int(ulog.start_timestamp) * 1000)
    g = data["vehicle_global_position"]
    for t, lat, lon, alt in zip(g["timestamp"], g["lat"], g["lon"], g["alt"]):
        log.fixes.append((int(t) * 1000, float(lat), float(lon), float(alt)))
    if "vehicle_attitude" in data:
        a = data["vehicle_attitude"]
        for k, t in enumerate(a["timestamp"]):
            log.attitudes.append((int(t) * 1000, np.array([a[f"q[{i}]"][k] for i in range(4)], dtype=float)))
    if "home_position" in data:
        h = data["home_position"]
        log.home = fr.GeoPoint(float(h["lat"][0]), float(h["lon"][0]), float(h["alt"][0]))
    if "vehicle_status" in data:
        s = data["vehicle_status"]
        last = None
        for k, t in enumerate(s["timestamp"]):
            nav, arming = int(s["nav_state"][k]), int(s["arming_state"][k])
            armed = arming == 2  # ARMING_STATE_ARMED
            log.telemetry.append((int(t) * 1000, {"flight_mode": f"nav_state {nav}", "armed": armed}))
            if (nav, armed) != last:
                log.events.append((int(t) * 1000, "mode", f"nav_state {nav}, {'armed' if armed else 'disarmed'}"))
                last = (nav, armed)
    if "battery_status" in data:
        b = data["battery_status"]
        for k, t in enumerate(b["timestamp"]):
            log.telemetry.append((int(t) * 1000, {"battery_voltage_v": float(b["voltage_v"][k]), "battery_remaining": float(b["remaining"][k])}))  # fmt: skip
    return log


def read_log(path: str | Path) -> FlightLog:
    suffix = Path(path).suffix.lower()
    if suffix == ".ulg":
        return read_ulog(path)
    if suffix in (".tlog", ".mavlink", ".bin_tlog"):
        return read_tlog(path)
    raise UserError(f"--log {path}: unknown log type {suffix!r}; give a MAVLink .tlog or a PX4 .ulg")
