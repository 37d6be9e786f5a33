"""The telemetry messages, one builder each, from snapshots: the autopilot's VehicleStatus, the estimate, the truth.

Pose messages carry the *estimate*; HIL_STATE_QUATERNION carries truth; GPS_RAW_INT the receiver's last
fix, errors and all.  ``time_boot_ms`` / ``time_usec`` are sim time since sim start.  The simulator fills
a :class:`Snapshot` (:meth:`sim.simulator.Simulator.telemetry_snapshot`); nothing here reads the
simulator, its controller or its airframe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as M

from flights.common.frames import geodetic_to_ned, ned_to_geodetic
from sim.control import G0


@dataclass(frozen=True)
class EstimateSnapshot:
    """What the estimator believes (NED at the origin, body FRD), and its variances."""

    p: tuple[float, float, float]
    v: tuple[float, float, float]
    q: tuple[float, float, float, float]  # (w, x, y, z), NED <- body
    rates: tuple[float, float, float]  # rad/s
    euler: tuple[float, float, float]  # roll, pitch, yaw
    velocity_body: tuple[float, float, float]
    pose_variance: tuple[float, ...]  # north, east, down, roll, pitch, yaw
    velocity_variance: tuple[float, float, float]
    initialised: bool
    gps_valid: bool

    @classmethod
    def of(cls, est) -> EstimateSnapshot:
        """Take one from a :class:`sim.estimator.Estimator` (or anything with its attributes)."""
        P = est.P
        return cls(
            tuple(float(c) for c in est.p), tuple(float(c) for c in est.v), tuple(float(c) for c in est.q),
            tuple(float(c) for c in est.rates), est.euler(), est.velocity_body(),
            tuple(float(P[i, i]) for i in (0, 1, 2, 6, 7, 8)), tuple(float(P[i, i]) for i in (3, 4, 5)),
            est.initialised, est.gps_valid,
        )  # fmt: skip


@dataclass(frozen=True)
class TruthSnapshot:
    """The vehicle as it really is: geodetic position, NED velocity, attitude, body rates, specific force."""

    geodetic: tuple[float, float, float]  # lat deg, lon deg, alt m AMSL
    velocity_ned: tuple[float, float, float]
    q: tuple[float, float, float, float]
    rates: tuple[float, float, float]
    specific_force: tuple[float, float, float]  # m/s^2, body FRD: what an accelerometer feels


@dataclass(frozen=True)
class BatterySnapshot:
    voltage: float
    current: float  # A
    remaining: float  # 0..1
    cells: int
    capacity_as: float  # ampere-seconds
    consumed_mah: float


class Snapshot:
    """Everything the telemetry reports besides the VehicleStatus, at sim time ``t_ns``.

    ``estimate``, ``truth`` and ``battery`` may be given as zero-argument callables, taken on first use:
    the simulator does so, because most 50 Hz ticks send only pose messages, and reading JSBSim's truth
    and the battery for every tick would cost the sim a fifth of its speed.
    """

    def __init__(self, t_ns: int, estimate, truth, battery, gps, throttle: float):
        self.t_ns = t_ns
        self.gps: tuple | None = gps  # the receiver's last fix ((n, e, d), (vn, ve, vd)), None without one
        self.throttle = throttle  # collective thrust / the rotors' maximum (VFR_HUD clamps it to 0..1)
        self._parts = {"estimate": estimate, "truth": truth, "battery": battery}

    def _part(self, name: str):
        value = self._parts[name]
        if callable(value):
            value = self._parts[name] = value()
        return value

    @property
    def estimate(self) -> EstimateSnapshot:
        return self._part("estimate")

    @property
    def truth(self) -> TruthSnapshot:
        return self._part("truth")

    @property
    def battery(self) -> BatterySnapshot:
        return self._part("battery")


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


def heartbeat(autopilot: int, base_mode: int, custom_mode: int, system_status: int):
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_OCTOROTOR, autopilot, base_mode, custom_mode, system_status, 3)


def attitude(t_ns: int, est: EstimateSnapshot):
    r, p, y = est.euler
    return M.MAVLink_attitude_message(t_ns // 1_000_000, r, p, y, *est.rates)


def attitude_quaternion(t_ns: int, est: EstimateSnapshot):
    return M.MAVLink_attitude_quaternion_message(t_ns // 1_000_000, *est.q, *est.rates, [0.0, 0.0, 0.0, 0.0])


def global_position_int(t_ns: int, est: EstimateSnapshot, height: float, geodetic: GeodeticOfNed):
    """The estimate in WGS84; ``height`` above home (the autopilot's)."""
    lat, lon, alt = geodetic(est.p[0], est.p[1], est.p[2])
    v = est.v
    hdg = int(round(math.degrees(est.euler[2]) % 360 * 100)) % 36000
    return M.MAVLink_global_position_int_message(
        t_ns // 1_000_000, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
        int(round(height * 1000)), _i16(v[0] * 100), _i16(v[1] * 100), _i16(v[2] * 100), hdg,
    )  # fmt: skip


def _local(p, origin_ned) -> tuple[float, float, float]:
    """A point of the sim's home frame in the estimator's local frame (whose origin is at ``origin_ned``)."""
    return (p[0] - origin_ned[0], p[1] - origin_ned[1], p[2] - origin_ned[2])


def local_position_ned(t_ns: int, est: EstimateSnapshot, origin_ned):
    return M.MAVLink_local_position_ned_message(t_ns // 1_000_000, *_local(est.p, origin_ned), *est.v)


def odometry(t_ns: int, est: EstimateSnapshot, origin_ned):
    pose_cov = [math.nan] * 21
    vel_cov = [math.nan] * 21
    for k, i in enumerate((0, 6, 11, 15, 18, 20)):  # the diagonal of the upper triangle, row-major
        pose_cov[i] = est.pose_variance[k]
        vel_cov[i] = est.velocity_variance[k] if k < 3 else math.nan
    vb = est.velocity_body
    return M.MAVLink_odometry_message(
        t_ns // 1000, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD, *_local(est.p, origin_ned), list(est.q), *vb,
        *est.rates, pose_cov, vel_cov, 0, M.MAV_ESTIMATOR_TYPE_GPS_INS, 100,
    )  # fmt: skip


def hil_state_quaternion(t_ns: int, truth: TruthSnapshot):
    lat, lon, alt = truth.geodetic
    vn, ve, vd = truth.velocity_ned
    fx, fy, fz = truth.specific_force
    tas = math.sqrt(vn * vn + ve * ve + vd * vd)
    return M.MAVLink_hil_state_quaternion_message(
        t_ns // 1000, list(truth.q), *truth.rates, int(round(lat * 1e7)), int(round(lon * 1e7)),
        int(round(alt * 1000)), _i16(vn * 100), _i16(ve * 100), _i16(vd * 100), _u16(tas * 100), _u16(tas * 100),
        _i16(fx / G0 * 1000), _i16(fy / G0 * 1000), _i16(fz / G0 * 1000),
    )  # fmt: skip


def gps_raw_int(t_ns: int, gps, geodetic: GeodeticOfNed):
    """The receiver's fix (``gps``: ((n, e, d), (vn, ve, vd)) or None: no fix)."""
    ok = gps is not None
    if ok:
        (gn, ge, gd), (vn, ve, _) = gps
        lat, lon, alt = geodetic(gn, ge, gd)
    else:
        lat = lon = alt = vn = ve = 0.0
    cog = int(round(math.degrees(math.atan2(ve, vn)) % 360 * 100)) % 36000
    return M.MAVLink_gps_raw_int_message(
        t_ns // 1000, M.GPS_FIX_TYPE_3D_FIX if ok else M.GPS_FIX_TYPE_NO_FIX, int(round(lat * 1e7)),
        int(round(lon * 1e7)), int(round(alt * 1000)), 80 if ok else 65535, 120 if ok else 65535,
        _u16(math.hypot(vn, ve) * 100), cog, 14 if ok else 0, int(round(alt * 1000)),
        300, 500, 50, 0, 0,
    )  # fmt: skip


_SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK
    | M.MAV_SYS_STATUS_GEOFENCE
)  # fmt: skip


def sys_status(st, est: EstimateSnapshot, b: BatterySnapshot, prearm_failing: bool):
    """Sensors present/enabled/healthy (a failure clears its bit), the battery; ``prearm_failing``: disarmed and
    an arming check fails."""
    health = _SENSORS
    if not (est.initialised and est.gps_valid):
        health &= ~M.MAV_SYS_STATUS_SENSOR_GPS
    if st.failed_motors:
        health &= ~M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    if st.battery_level:
        health &= ~M.MAV_SYS_STATUS_SENSOR_BATTERY
    if st.fence_breached:
        health &= ~M.MAV_SYS_STATUS_GEOFENCE
    if prearm_failing:
        health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
    return M.MAVLink_sys_status_message(
        _SENSORS, _SENSORS, health, 200, _u16(b.voltage * 1000), _i16(b.current * 100),
        int(round(b.remaining * 100)), 0, 0, 0, 0, 0, 0, 0, 0, 0,
    )  # fmt: skip


def battery_status(b: BatterySnapshot, params):
    """Cell voltages, current, charge and its state against the BAT_*_THR parameters."""
    cell = _u16(b.voltage / b.cells * 1000)
    volts = [cell] * min(b.cells, 10) + [65535] * (10 - min(b.cells, 10))
    state = (
        M.MAV_BATTERY_CHARGE_STATE_EMERGENCY if b.remaining < params["BAT_EMERGEN_THR"]
        else M.MAV_BATTERY_CHARGE_STATE_CRITICAL if b.remaining < params["BAT_CRIT_THR"]
        else M.MAV_BATTERY_CHARGE_STATE_LOW if b.remaining < params["BAT_LOW_THR"]
        else M.MAV_BATTERY_CHARGE_STATE_OK
    )  # fmt: skip
    left = int(b.remaining * b.capacity_as / max(b.current, 0.1))
    return M.MAVLink_battery_status_message(
        0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, volts, _i16(b.current * 100),
        int(b.consumed_mah), -1, int(round(b.remaining * 100)), left, state, [0, 0, 0, 0], 0, 0,
    )  # fmt: skip


def extended_sys_state(st):
    landed = st.landed_state if st.armed else M.MAV_LANDED_STATE_ON_GROUND
    return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, landed)


def home_position(t_ns: int, st, origin_ned):
    h = st.home
    hn, he, hd = _local(st.home_ned, origin_ned)
    return M.MAVLink_home_position_message(
        int(round(h.lat * 1e7)), int(round(h.lon * 1e7)), int(round(h.alt * 1000)), hn, he, hd,
        [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, t_ns // 1000,
    )  # fmt: skip


def gps_global_origin(t_ns: int, origin):
    """Where the estimator's local frame has its (0, 0, 0) (PX4: the first GPS fix; ``--estimator-origin``)."""
    return M.MAVLink_gps_global_origin_message(
        int(round(origin[0] * 1e7)), int(round(origin[1] * 1e7)), int(round(origin[2] * 1000)), t_ns // 1000
    )


def mission_current(seq: int, total: int, state: int, home_offset: int):
    """The autopilot's (item, count, MissionState), numbered as on the wire (``home_offset``: ArduPilot's item 0)."""
    return M.MAVLink_mission_current_message(seq + home_offset, total + home_offset if total else 0, state, 0)


def vfr_hud(st, est: EstimateSnapshot, height: float, throttle: float):
    v = est.v
    gs = math.hypot(v[0], v[1])
    thr = int(min(max(throttle, 0), 1) * 100)
    return M.MAVLink_vfr_hud_message(gs, gs, int(math.degrees(est.euler[2]) % 360), thr, st.home.alt + height, -v[2])


def autopilot_version(flavour):
    caps = (
        M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | flavour.param_encoding | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
        | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    )  # fmt: skip
    uid = 0x5541564445505448  # "UAVDEPTH"
    return M.MAVLink_autopilot_version_message(
        caps, flavour.version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid, [0] * 18
    )


def _i16(v: float) -> int:
    return int(max(-32768, min(32767, round(v))))


def _u16(v: float) -> int:
    return int(max(0, min(65535, round(v))))
