"""The cascaded multicopter controller (PX4's structure): position -> velocity -> acceleration/attitude -> rates.

* :class:`PositionController` (50 Hz): P on position -> velocity setpoint
  (plus feed-forward, limited to the horizontal/up/down speed limits), PI on
  velocity -> acceleration setpoint (limited horizontally), then
  acceleration -> thrust vector: the body z axis points along
  ``-(a - g)``, tilt limited to ``tilt_max``, collective thrust
  ``m * |a - g|``.  The velocity integrator runs only while the velocity
  setpoint is unsaturated or already met (no wind-up during long moves, so
  no overshoot, yet drag is trimmed out at cruise).
* :class:`AttitudeController` (250 Hz): tilt first (roll/pitch rates turn
  the body z axis onto the desired one), yaw second (rate from the heading
  error alone), then rate PID (D on the gyro, low-passed at 30 Hz) with
  gyroscopic feed-forward -> body torques.
* :class:`FlightController`: both plus the mixer (:mod:`sim.mixer`).

Everything is plain-float Python (no numpy) because it runs 250 times a sim
second at 50x real time; ``tuple`` 3-vectors in NED or body FRD.

Gains were tuned on the model in sim/aircraft: the velocity loop (5 /s)
sits well above the position loop (1 /s), damping ratio > 1, the rate loop
(~14 rad/s) below the motor bandwidth (1 / 0.035 s = 29 rad/s).  With
perfect sensors (tests/sim/test_control.py) they give: hover within 0.01 m,
a 10 m horizontal step settled to 2 % in 3.6 s with no overshoot, a 10 m
climb in 4.9 s (limited by MPC_Z_VEL_MAX_UP = 3 m/s), 7.96 m/s on an
8 m/s leg.  With the default sensor noise the hover error is the
estimator's (GPS wander), ~0.3 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

G0 = 9.80665  # standard gravity, m/s^2: the one definition for the whole sim


@dataclass
class PositionGains:
    kp_xy: float = 1.0  # 1/s
    kp_z: float = 1.2
    kv_xy: float = 5.0  # 1/s
    ki_xy: float = 0.5  # 1/s^2
    kv_z: float = 5.0
    ki_z: float = 3.0
    acc_xy_max: float = 5.0  # m/s^2 (MPC_ACC_HOR)
    tilt_max: float = math.radians(35.0)  # MPC_TILTMAX_AIR
    int_xy_max: float = 3.0  # m/s^2 of integrator authority (wind)
    int_z_max: float = 4.0


@dataclass
class AttitudeGains:
    k_att: tuple[float, float, float] = (7.0, 7.0, 3.0)  # 1/s (MC_ROLL_P, MC_PITCH_P, MC_YAW_P)
    k_rate: tuple[float, float, float] = (14.0, 14.0, 5.0)  # 1/s
    ki_rate: tuple[float, float, float] = (4.0, 4.0, 1.0)
    kd_rate: tuple[float, float, float] = (0.12, 0.12, 0.0)  # s
    rate_max: tuple[float, float, float] = (math.radians(220), math.radians(220), math.radians(120))


@dataclass
class Setpoint:
    """What the navigator asks of the position controller.

    ``position`` None means velocity control (OFFBOARD velocity, GPS-loss
    descent); components of ``position`` that are NaN are velocity-controlled
    too.  ``velocity`` is feed-forward on top of the position loop.
    """

    position: tuple[float, float, float] | None = None
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw: float = 0.0
    speed_xy: float = 5.0  # m/s limit
    speed_up: float = 3.0
    speed_down: float = 1.5


class PositionController:
    def __init__(self, mass: float, gains: PositionGains | None = None):
        self.mass = mass
        self.g = gains or PositionGains()
        self.reset()

    def reset(self) -> None:
        self.int_n = self.int_e = self.int_d = 0.0
        self.last_acc = (0.0, 0.0, 0.0)

    def update(self, sp: Setpoint, pos, vel, dt: float, yaw_now: float):
        """-> (thrust N, q_sp (w,x,y,z), acceleration setpoint NED)."""
        g = self.g
        # position -> velocity
        vn, ve, vd = sp.velocity
        p = sp.position
        if p is not None:
            if not math.isnan(p[0]):
                vn += g.kp_xy * (p[0] - pos[0])
            if not math.isnan(p[1]):
                ve += g.kp_xy * (p[1] - pos[1])
            if not math.isnan(p[2]):
                vd += g.kp_z * (p[2] - pos[2])
        sat_xy = False
        hs = math.hypot(vn, ve)
        if hs > sp.speed_xy:
            k = sp.speed_xy / hs
            vn, ve = vn * k, ve * k
            sat_xy = True
        sat_z = False
        if vd < -sp.speed_up:
            vd, sat_z = -sp.speed_up, True
        elif vd > sp.speed_down:
            vd, sat_z = sp.speed_down, True
        # velocity -> acceleration (PI, conditional integration)
        en, ee, ed = vn - vel[0], ve - vel[1], vd - vel[2]
        an = g.kv_xy * en + self.int_n
        ae = g.kv_xy * ee + self.int_e
        ad = g.kv_z * ed + self.int_d
        ha = math.hypot(an, ae)
        if ha > g.acc_xy_max:
            k = g.acc_xy_max / ha
            an, ae = an * k, ae * k
        elif not sat_xy or en * en + ee * ee < 0.25:  # saturated but on speed (cruise): still trim out drag
            self.int_n = _clamp(self.int_n + g.ki_xy * en * dt, g.int_xy_max)
            self.int_e = _clamp(self.int_e + g.ki_xy * ee * dt, g.int_xy_max)
        if not sat_z:
            self.int_d = _clamp(self.int_d + g.ki_z * ed * dt, g.int_z_max)
        # acceleration -> thrust vector: specific force f = a - g (NED), body z along -f
        fz = ad - G0
        fz = min(fz, -0.15 * G0)  # never ask to be pulled down harder than ~0.85 g: keep some thrust
        hmax = -fz * math.tan(g.tilt_max)
        hf = math.hypot(an, ae)
        if hf > hmax:
            k = hmax / hf
            an, ae = an * k, ae * k
        fn, fe = an, ae
        norm = math.sqrt(fn * fn + fe * fe + fz * fz)
        thrust = self.mass * norm
        self.last_acc = (an, ae, fz + G0)
        return thrust, _attitude_from_thrust_dir(fn / norm, fe / norm, fz / norm, sp.yaw), self.last_acc


class AttitudeController:
    def __init__(self, inertia, gains: AttitudeGains | None = None):
        self.J = tuple(inertia)
        self.g = gains or AttitudeGains()
        self.reset()

    def reset(self) -> None:
        self.int = [0.0, 0.0, 0.0]
        self.dterm = [0.0, 0.0, 0.0]
        self.prev_rate = None

    def update(self, q, q_sp, rates, dt: float, integrate: bool = True):
        """Attitude q and setpoint (w,x,y,z, NED<-body), gyro rates (rad/s) -> body torques (N m).

        Tilt first, yaw second (PX4's reduced-attitude idea): the roll/pitch rates turn the body z axis
        straight onto the desired one, whatever the heading error, and the yaw rate follows the heading
        error on its own.  A single error quaternion would couple a large heading change into the tilt
        and bend the path at every waypoint turn.
        """
        g = self.g
        w, x, y, z = q
        a, b, c, d = q_sp
        # body z axes in NED (third columns of the rotation matrices)
        zx, zy, zz = 2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)
        dx, dy, dz = 2 * (b * d + a * c), 2 * (c * d - a * b), 1 - 2 * (b * b + c * c)
        # rotation axis z x z_d (NED), scaled from sin(angle) to the angle itself
        ex, ey, ez = zy * dz - zz * dy, zz * dx - zx * dz, zx * dy - zy * dx
        sin_a = math.sqrt(ex * ex + ey * ey + ez * ez)
        cos_a = zx * dx + zy * dy + zz * dz
        k = math.atan2(sin_a, cos_a) / sin_a if sin_a > 1e-9 else 1.0
        ex, ey, ez = ex * k, ey * k, ez * k
        # into body axes: R^T e
        bx = (1 - 2 * (y * y + z * z)) * ex + 2 * (x * y + w * z) * ey + 2 * (x * z - w * y) * ez
        by = 2 * (x * y - w * z) * ex + (1 - 2 * (x * x + z * z)) * ey + 2 * (y * z + w * x) * ez
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        yaw_sp = math.atan2(2 * (a * d + b * c), 1 - 2 * (c * c + d * d))
        yaw_err = (yaw_sp - yaw + math.pi) % (2 * math.pi) - math.pi
        rsp = [g.k_att[0] * bx, g.k_att[1] * by, g.k_att[2] * yaw_err]
        for i in range(3):
            m = g.rate_max[i]
            rsp[i] = m if rsp[i] > m else (-m if rsp[i] < -m else rsp[i])
        p, qq, r = rates
        prev = self.prev_rate or rates
        self.prev_rate = rates
        J = self.J
        tau = []
        # the D term acts on the gyro's derivative, low-passed at ~30 Hz (PX4's MC_DTERM_CUTOFF): raw
        # differences of a noisy gyro would shake the motors
        a = 1.0 - math.exp(-dt * 2 * math.pi * 30.0) if dt > 0 else 1.0
        for i, om in enumerate(rates):
            e = rsp[i] - om
            if integrate:
                self.int[i] = _clamp(self.int[i] + g.ki_rate[i] * e * dt, 0.5)
            raw = -(om - prev[i]) / dt if dt > 0 else 0.0
            self.dterm[i] += a * (raw - self.dterm[i])
            tau.append(J[i] * (g.k_rate[i] * e + self.int[i] + g.kd_rate[i] * self.dterm[i]))
        # gyroscopic feed-forward omega x J omega
        tau[0] += (J[2] - J[1]) * qq * r
        tau[1] += (J[0] - J[2]) * p * r
        tau[2] += (J[1] - J[0]) * p * qq
        return tau, rsp


def _clamp(v: float, m: float) -> float:
    return m if v > m else (-m if v < -m else v)


def _attitude_from_thrust_dir(zx: float, zy: float, zz: float, yaw: float):
    """The attitude that points the thrust (body -z) along the unit NED vector (zx, zy, zz) at heading ``yaw``.

    The body z axis (down) is the negated thrust direction; x is the yaw
    direction projected onto the plane normal to z (PX4's bodyzToAttitude).
    """
    bz = (-zx, -zy, -zz)
    yc = (-math.sin(yaw), math.cos(yaw), 0.0)
    # x = yc cross z
    bx = (yc[1] * bz[2] - yc[2] * bz[1], yc[2] * bz[0] - yc[0] * bz[2], yc[0] * bz[1] - yc[1] * bz[0])
    n = math.sqrt(bx[0] ** 2 + bx[1] ** 2 + bx[2] ** 2) or 1.0
    bx = (bx[0] / n, bx[1] / n, bx[2] / n)
    by = (bz[1] * bx[2] - bz[2] * bx[1], bz[2] * bx[0] - bz[0] * bx[2], bz[0] * bx[1] - bz[1] * bx[0])
    # rotation matrix columns bx, by, bz -> quaternion (Shepperd)
    m00, m11, m22 = bx[0], by[1], bz[2]
    tr = m00 + m11 + m22
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        return (0.25 * s, (by[2] - bz[1]) / s, (bz[0] - bx[2]) / s, (bx[1] - by[0]) / s)
    if m00 > m11 and m00 > m22:
        s = math.sqrt(1.0 + m00 - m11 - m22) * 2
        return ((by[2] - bz[1]) / s, 0.25 * s, (by[0] + bx[1]) / s, (bz[0] + bx[2]) / s)
    if m11 > m22:
        s = math.sqrt(1.0 + m11 - m00 - m22) * 2
        return ((bz[0] - bx[2]) / s, (by[0] + bx[1]) / s, 0.25 * s, (bz[1] + by[2]) / s)
    s = math.sqrt(1.0 + m22 - m00 - m11) * 2
    return ((bx[1] - by[0]) / s, (bz[0] + bx[2]) / s, (bz[1] + by[2]) / s, 0.25 * s)


class FlightController:
    """The whole cascade plus the mixer: a :class:`Setpoint` and the estimate in, eight motor commands out."""

    def __init__(self, airframe):
        from sim.mixer import Mixer

        self.af = airframe
        self.position = PositionController(airframe.mass)
        self.attitude = AttitudeController(airframe.inertia)
        self.mixer = Mixer(airframe)
        self.thrust = 0.0
        self.q_sp = (1.0, 0.0, 0.0, 0.0)
        self.acc_sp = (0.0, 0.0, 0.0)
        self.rate_sp = [0.0, 0.0, 0.0]

    def reset(self) -> None:
        self.position.reset()
        self.attitude.reset()

    def update_position(self, sp: Setpoint, est, dt: float) -> None:
        self.thrust, self.q_sp, self.acc_sp = self.position.update(sp, est.p, est.v, dt, est.yaw())

    def update_rates(self, est, dt: float, integrate: bool = True) -> list[float]:
        tau, self.rate_sp = self.attitude.update(est.q, self.q_sp, est.rates, dt, integrate)
        return self.mixer.mix(tau[0], tau[1], tau[2], self.thrust)
