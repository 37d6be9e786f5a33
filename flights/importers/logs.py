"""Flight logs of other tools, read into a :class:`FlightLog` on the log's own clock.

* **MAVLink telemetry log (.tlog)** — a QGroundControl/MAVProxy/dronekit tlog
  is a sequence of (8-byte big-endian µs UNIX time, MAVLink packet); read with
  pymavlink.  Positions come from GLOBAL_POSITION_INT, attitude from ATTITUDE;
  HEARTBEAT gives mode/armed, SYS_STATUS the battery, MISSION_ITEM_REACHED and
  STATUSTEXT the events.  The flight clock is the log's.

  A GLOBAL_POSITION_INT is a position only once the GPS has had a 3D fix
  (GPS_RAW_INT ``fix_type >= 3``, when the log has GPS_RAW_INT at all) and
  only when it is not lat = lon = 0 (what an autopilot sends before its
  fix).  Its altitude is trusted only within :data:`MAX_ALT_DISAGREEMENT_M`
  of the latest 3D fix's: ArduPilot reports altitude above its boot point
  until its altitude origin is set (measured in dronekit's
  ``examples/flight_replay/flight.tlog``: 1.25 m "AMSL" for 84 s after the
  fix, then 589.75 m).  Home is the first HOME_POSITION that is not
  lat = lon = 0, else the first position that passed those checks.
* **PX4 ULog (.ulg)** — read with pyulog: ``vehicle_global_position``, or,
  when a log has none (PX4's default logging profile of some versions leaves
  it out), ``vehicle_local_position`` with its own reference (``ref_lat``,
  ``ref_lon``, ``ref_alt``; only samples with ``xy_global`` and ``z_global``
  set; also when ``vehicle_global_position`` is there but never valid);
  ``vehicle_attitude`` (q), ``vehicle_status``, ``battery_status``.  Home
  is the first ``home_position`` with ``valid_hpos`` (PX4 logs one with
  lat = lon = 0 before it has a fix), else the first position.  The clock
  is the ULog's (µs since boot).

What was dropped, and why, is counted in :attr:`FlightLog.stats`; the
importer writes it into the record's ``import`` metadata.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flights.common import frames as fr
from flights.common.errors import UserError

MAX_ALT_DISAGREEMENT_M = 100.0
"""A GLOBAL_POSITION_INT whose altitude is further than this from the latest 3D
GPS fix's is not a position (the estimator's altitude origin is not set yet).
GPS altitude is good to tens of metres; an unset origin is off by the site's
elevation (588 m in the dronekit log)."""


@dataclass
class FlightLog:
    """Telemetry from another tool's log, on that log's clock (ns)."""

    source: str
    start_ns: int
    home: fr.GeoPoint | None = None
    home_source: str = ""
    fixes: list[tuple[int, float, float, float]] = field(default_factory=list)  # t, lat, lon, alt AMSL
    attitudes: list[tuple[int, np.ndarray]] = field(default_factory=list)  # t, q NED<-body
    telemetry: list[tuple[int, dict]] = field(default_factory=list)
    events: list[tuple[int, str, str]] = field(default_factory=list)  # t, kind, text
    end_ns: int = 0
    first_3d_fix: fr.GeoPoint | None = None  # the GPS receiver's own first 3D fix, where the log has one
    stats: dict = field(default_factory=dict)  # position samples read / dropped, by reason

    def span_s(self, t0_ns: int | None = None) -> tuple[float, float]:
        """(first, last) position time in seconds after ``t0_ns`` (default: the log's start)."""
        t0 = self.start_ns if t0_ns is None else t0_ns
        return (self.fixes[0][0] - t0) / 1e9, (self.fixes[-1][0] - t0) / 1e9


def _home_from_first_fix(log: FlightLog, what: str) -> None:
    if log.home is None and log.fixes:
        log.home = fr.GeoPoint(*log.fixes[0][1:])
        log.home_source = what


# ---------------------------------------------------------------------------
# MAVLink telemetry log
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
    has_gps_raw = False
    gps_alt = None  # altitude of the latest 3D fix (m AMSL)
    stats = {"position_messages": 0, "dropped_before_3d_fix": 0, "dropped_zero_lat_lon": 0,
             "dropped_altitude_unreferenced": 0, "home_position_zero": 0}  # fmt: skip
    t = 0
    while True:
        try:
            msg = conn.recv_match(blocking=False)
        except Exception as exc:  # a torn tail: keep what was read
            if log is not None:
                log.events.append((t, "import", f"log ends damaged: {exc}"))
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
        if mtype == "GPS_RAW_INT":
            has_gps_raw = True
            if msg.fix_type >= 3 and (msg.lat, msg.lon) != (0, 0):
                gps_alt = msg.alt / 1e3
                if log.first_3d_fix is None:
                    log.first_3d_fix = fr.GeoPoint(msg.lat / 1e7, msg.lon / 1e7, gps_alt)
                    log.events.append((t, "gps", f"GPS 3D fix ({msg.satellites_visible} satellites)"))
        elif mtype == "GLOBAL_POSITION_INT":
            stats["position_messages"] += 1
            lat, lon, alt = msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1e3
            if (msg.lat, msg.lon) == (0, 0):
                stats["dropped_zero_lat_lon"] += 1
            elif has_gps_raw and log.first_3d_fix is None:
                stats["dropped_before_3d_fix"] += 1
            elif gps_alt is not None and abs(alt - gps_alt) > MAX_ALT_DISAGREEMENT_M:
                stats["dropped_altitude_unreferenced"] += 1
            else:
                log.fixes.append((t, lat, lon, alt))
            log.telemetry.append((t, {"ground_speed_m_s": math.hypot(msg.vx, msg.vy) / 100.0,
                                      "climb_rate_m_s": -msg.vz / 100.0,
                                      "velocity_ned_m_s": [msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0]}))  # fmt: skip
        elif mtype == "ATTITUDE":
            log.attitudes.append((t, fr.quat_from_euler(msg.roll, msg.pitch, msg.yaw)))
        elif mtype == "HOME_POSITION" and log.home is None:
            if (msg.latitude, msg.longitude) == (0, 0):
                stats["home_position_zero"] += 1
            else:
                log.home = fr.GeoPoint(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1e3)
                log.home_source = "HOME_POSITION"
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
    if log is None or not stats["position_messages"]:
        raise UserError(f"--log {path}: no GLOBAL_POSITION_INT messages in {n} read; is it a MAVLink telemetry log?")
    log.end_ns, log.stats = t, stats
    if not log.fixes:
        why = ", ".join(f"{v} {k.removeprefix('dropped_').replace('_', ' ')}" for k, v in stats.items() if k.startswith("dropped") and v)  # fmt: skip
        raise UserError(
            f"--log {path}: none of its {stats['position_messages']} GLOBAL_POSITION_INT messages is a position "
            f"({why}); the GPS never had a 3D fix in this log"
        )
    _home_from_first_fix(log, "first GLOBAL_POSITION_INT after a 3D GPS fix" if has_gps_raw else "first GLOBAL_POSITION_INT")  # fmt: skip
    return log


# ---------------------------------------------------------------------------
# PX4 ULog
# ---------------------------------------------------------------------------

_ULOG_TOPICS = ["vehicle_global_position", "vehicle_local_position", "vehicle_attitude", "vehicle_status",
                "battery_status", "home_position"]  # fmt: skip


def _ulog_positions(path: Path, data: dict, log: FlightLog) -> None:
    """Fill ``log.fixes`` from vehicle_global_position, else from vehicle_local_position and its reference."""
    if "vehicle_global_position" in data:
        g = data["vehicle_global_position"]
        lat, lon, alt = (np.asarray(g[k], dtype=float) for k in ("lat", "lon", "alt"))
        ok = np.isfinite(lat) & np.isfinite(lon) & np.isfinite(alt) & ((lat != 0) | (lon != 0))
        log.stats.update(position_source="vehicle_global_position", position_messages=len(lat),
                         dropped_invalid=int((~ok).sum()))  # fmt: skip
        for t, a, b, c in zip(g["timestamp"][ok], lat[ok], lon[ok], alt[ok]):
            log.fixes.append((int(t) * 1000, float(a), float(b), float(c)))
        if log.fixes or "vehicle_local_position" not in data:
            return
    if "vehicle_local_position" not in data:
        raise UserError(
            f"--log {path}: neither vehicle_global_position nor vehicle_local_position is logged; "
            "nothing gives the vehicle's position"
        )
    lp = data["vehicle_local_position"]
    need = ("x", "y", "z", "ref_lat", "ref_lon", "ref_alt", "xy_global", "z_global")
    missing = [k for k in need if k not in lp]
    if missing:
        raise UserError(f"--log {path}: no vehicle_global_position, and vehicle_local_position lacks {', '.join(missing)}")  # fmt: skip
    x, y, z, rlat, rlon, ralt = (np.asarray(lp[k], dtype=float) for k in need[:6])
    ok = (lp["xy_global"] != 0) & (lp["z_global"] != 0)
    ok &= np.isfinite(x) & np.isfinite(y) & np.isfinite(z) & np.isfinite(rlat) & np.isfinite(rlon) & np.isfinite(ralt)
    ok &= (rlat != 0) | (rlon != 0)
    if "position_source" in log.stats:  # vehicle_global_position was logged but never valid
        log.stats["vehicle_global_position_invalid"] = log.stats.pop("dropped_invalid")
    log.stats.update(position_source="vehicle_local_position + ref_lat/ref_lon/ref_alt", position_messages=len(x),
                     dropped_no_global_reference=int((~ok).sum()))  # fmt: skip
    if not ok.any():
        raise UserError(
            f"--log {path}: no vehicle_global_position, and none of the {len(x)} vehicle_local_position samples has "
            "a global reference (xy_global/z_global never set: the estimator had no GPS); nothing places the frames"
        )
    refs = np.stack([rlat, rlon, ralt], axis=1)
    geo = np.empty((len(x), 3))
    for ref in np.unique(refs[ok], axis=0):  # the reference moves when the estimator resets its origin
        sel = ok & np.all(refs == ref, axis=1)
        geo[sel] = fr.ned_to_geodetic(x[sel], y[sel], z[sel], fr.GeoPoint(*ref))
    for t, (a, b, c) in zip(lp["timestamp"][ok], geo[ok]):
        log.fixes.append((int(t) * 1000, float(a), float(b), float(c)))


def read_ulog(path: str | Path) -> FlightLog:
    from pyulog import ULog

    path = Path(path)
    if not path.is_file():
        raise UserError(f"--log {path}: no such file")
    try:
        ulog = ULog(str(path), _ULOG_TOPICS)
    except Exception as exc:
        raise UserError(f"--log {path}: cannot read it as a PX4 ULog ({exc})") from None
    data = {}
    for d in ulog.data_list:  # instance 0 of each topic
        if d.multi_id == 0 or d.name not in data:
            data[d.name] = d.data
    log = FlightLog(str(path), int(ulog.start_timestamp) * 1000, end_ns=int(ulog.last_timestamp) * 1000)
    _ulog_positions(path, data, log)
    if not log.fixes:
        raise UserError(f"--log {path}: vehicle_global_position has no valid sample (all nan or lat = lon = 0)")
    if "vehicle_attitude" in data:
        a = data["vehicle_attitude"]
        for k, t in enumerate(a["timestamp"]):
            log.attitudes.append((int(t) * 1000, np.array([a[f"q[{i}]"][k] for i in range(4)], dtype=float)))
    if "home_position" in data:
        h = data["home_position"]
        valid = np.isfinite(h["lat"]) & np.isfinite(h["lon"]) & ((h["lat"] != 0) | (h["lon"] != 0))
        for flag in ("valid_hpos", "valid_alt"):
            if flag in h:
                valid &= h[flag] != 0
        log.stats["home_position_invalid"] = int((~valid).sum())
        if valid.any():
            k = int(np.argmax(valid))
            log.home = fr.GeoPoint(float(h["lat"][k]), float(h["lon"][k]), float(h["alt"][k]))
            log.home_source = "home_position"
    _home_from_first_fix(log, f"first {log.stats['position_source'].split(' ')[0]} sample")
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
