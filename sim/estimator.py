"""The state estimator the autopilot flies on: a 15-state error-state EKF (like PX4's EKF2, much smaller).

Nominal state: position and velocity (NED, m, m/s, relative to home),
attitude q (w, x, y, z; NED <- body), accelerometer and gyro biases.
Error state (15): dp, dv, dtheta (a small rotation applied on the NED side:
R_true = (I + [dtheta]x) R_est), d accel bias, d gyro bias.

* :meth:`predict_imu` runs every IMU sample (250 Hz) and propagates the
  nominal state in plain Python (cheap);
* :meth:`propagate_covariance` runs every 5th sample (50 Hz) with the mean
  specific force and attitude of the interval, as EKF2 does with its
  down-sampled IMU;
* fusions: GPS position + velocity (10 Hz), baro height (50 Hz), compass
  heading (50 Hz).  GPS velocity against the rotated accelerometer is what
  makes tilt observable on a multicopter, whose accelerometer reads mostly
  thrust, not gravity (so a plain complementary filter would be wrong in
  every acceleration).

Without GPS (the gps-loss fault) position and velocity dead-reckon on the
IMU and baro; :attr:`gps_valid` goes False after 1 s without a fix.
"""

from __future__ import annotations

import math

import numpy as np

from sim.control import G0


class Estimator:
    def __init__(self):
        self.p = [0.0, 0.0, 0.0]
        self.v = [0.0, 0.0, 0.0]
        self.q = (1.0, 0.0, 0.0, 0.0)
        self.ba = [0.0, 0.0, 0.0]
        self.bg = [0.0, 0.0, 0.0]
        self.P = np.diag([1.0] * 3 + [0.25] * 3 + [0.01, 0.01, 0.1] + [0.01] * 3 + [1e-5] * 3)
        self.initialised = False
        self.rates = (0.0, 0.0, 0.0)  # bias-corrected gyro, for the rate controller
        self.accel_ned = (0.0, 0.0, 0.0)
        self._acc_sum = [0.0, 0.0, 0.0]
        self._n_acc = 0
        self._dt_acc = 0.0
        self.t = 0.0
        self.last_gps_t = -1e9
        self.innovation_gps = 0.0
        self._F = np.eye(15)
        self._I3 = np.eye(3)
        # process noise densities: accel white noise, gyro white noise, accel / gyro bias random walks
        self._q_density = np.array([0.0] * 3 + [0.05**2] * 3 + [0.0005**2] * 3 + [1e-3**2] * 3 + [1e-4**2] * 3)

    # --- state access ---------------------------------------------------------

    @property
    def gps_valid(self) -> bool:
        return self.t - self.last_gps_t < 1.0

    def yaw(self) -> float:
        w, x, y, z = self.q
        return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))

    # Scalar forms of flights.common.frames' conversions for this estimate, for the 50-250 Hz loops where
    # numpy's per-call overhead dominates; tests/sim/test_vehicle.py checks they agree with frames.py.

    def euler(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) of the estimate, ZYX, radians."""
        w, x, y, z = self.q
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        return roll, pitch, self.yaw()

    def velocity_body(self) -> tuple[float, float, float]:
        """The estimated velocity in body FRD (R^T v)."""
        w, x, y, z = self.q
        vn, ve, vd = self.v
        return (
            (1 - 2 * (y * y + z * z)) * vn + 2 * (x * y + w * z) * ve + 2 * (x * z - w * y) * vd,
            2 * (x * y - w * z) * vn + (1 - 2 * (x * x + z * z)) * ve + 2 * (y * z + w * x) * vd,
            2 * (x * z + w * y) * vn + 2 * (y * z - w * x) * ve + (1 - 2 * (x * x + y * y)) * vd,
        )

    # --- initialisation -------------------------------------------------------

    def initialise(self, accel, heading: float, position, velocity) -> None:
        """Level from gravity (at rest, the accelerometer reads -g along the body's up), yaw from the compass."""
        ax, ay, az = accel
        roll = math.atan2(-ay, -az)
        pitch = math.atan2(ax, math.hypot(ay, az))
        cr, sr = math.cos(roll / 2), math.sin(roll / 2)
        cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
        cy, sy = math.cos(heading / 2), math.sin(heading / 2)
        self.q = (
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        )
        self.p = [float(c) for c in position]
        self.v = [float(c) for c in velocity]
        self.initialised = True

    # --- prediction ------------------------------------------------------------

    def predict_imu(self, gyro, accel, dt: float) -> None:
        bg, ba = self.bg, self.ba
        wx, wy, wz = gyro[0] - bg[0], gyro[1] - bg[1], gyro[2] - bg[2]
        self.rates = (wx, wy, wz)
        fx, fy, fz = accel[0] - ba[0], accel[1] - ba[1], accel[2] - ba[2]
        # attitude: q <- q (x) exp(w dt)
        w, x, y, z = self.q
        hx, hy, hz = 0.5 * wx * dt, 0.5 * wy * dt, 0.5 * wz * dt
        w, x, y, z = (
            w - x * hx - y * hy - z * hz,
            x + w * hx + y * hz - z * hy,
            y + w * hy - x * hz + z * hx,
            z + w * hz + x * hy - y * hx,
        )
        n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
        self.q = (w * n, x * n, y * n, z * n)
        w, x, y, z = self.q
        # specific force to NED, plus gravity
        an = (1 - 2 * (y * y + z * z)) * fx + 2 * (x * y - w * z) * fy + 2 * (x * z + w * y) * fz
        ae = 2 * (x * y + w * z) * fx + (1 - 2 * (x * x + z * z)) * fy + 2 * (y * z - w * x) * fz
        ad = 2 * (x * z - w * y) * fx + 2 * (y * z + w * x) * fy + (1 - 2 * (x * x + y * y)) * fz + G0
        self.accel_ned = (an, ae, ad)
        p, v = self.p, self.v
        p[0] += (v[0] + 0.5 * an * dt) * dt
        p[1] += (v[1] + 0.5 * ae * dt) * dt
        p[2] += (v[2] + 0.5 * ad * dt) * dt
        v[0] += an * dt
        v[1] += ae * dt
        v[2] += ad * dt
        s = self._acc_sum
        s[0] += fx
        s[1] += fy
        s[2] += fz
        self._n_acc += 1
        self._dt_acc += dt
        self.t += dt

    def propagate_covariance(self) -> None:
        dt = self._dt_acc
        if dt <= 0:
            return
        k = 1.0 / self._n_acc
        f = np.array(self._acc_sum) * k
        self._acc_sum = [0.0, 0.0, 0.0]
        self._n_acc = 0
        self._dt_acc = 0.0
        R = _rotmat(self.q)
        F = self._F  # identity plus the blocks that change: written in place, no allocation per call
        F[0:3, 3:6] = self._I3 * dt
        F[3:6, 6:9] = -_skew(R @ f) * dt
        F[3:6, 9:12] = -R * dt
        F[6:9, 12:15] = -R * dt
        P = F @ self.P @ F.T
        P.flat[::16] += self._q_density * dt  # process noise on the diagonal
        self.P = P

    # --- fusion ---------------------------------------------------------------

    def fuse_gps(self, pos, vel) -> None:
        self.last_gps_t = self.t
        z = np.array([*pos, *vel]) - np.array([*self.p, *self.v])
        H = np.zeros((6, 15))
        H[:, 0:6] = np.eye(6)
        Rm = np.diag([0.35**2, 0.35**2, 0.55**2, 0.1**2, 0.1**2, 0.1**2])
        self.innovation_gps = float(np.linalg.norm(z[:3]))
        self._update(z, H, Rm)

    def fuse_baro(self, height_m: float) -> None:
        # H picks the down position alone: the scalar update reduces to a column of P
        P = self.P
        Ph = P[:, 2].copy()
        s = Ph[2] + 0.3**2
        K = Ph / s
        P -= np.outer(K, Ph)
        self._inject(K * (-height_m - self.p[2]))

    def fuse_heading(self, yaw_meas: float) -> None:
        R = _rotmat(self.q)
        den = R[0, 0] ** 2 + R[1, 0] ** 2
        if den < 0.1:  # pointing near vertical: heading undefined
            return
        h = np.zeros(15)
        h[6:9] = [-R[0, 0] * R[2, 0] / den, -R[1, 0] * R[2, 0] / den, 1.0]
        err = (yaw_meas - self.yaw() + math.pi) % (2 * math.pi) - math.pi
        self._update_scalar(err, h, 0.03**2)

    def _update_scalar(self, innov: float, h, r: float) -> None:
        P = self.P
        Ph = P @ h
        s = float(h @ Ph) + r
        K = Ph / s
        self.P = P - np.outer(K, Ph)
        self.P = 0.5 * (self.P + self.P.T)
        self._inject(K * innov)

    def _update(self, innov, H, Rm) -> None:
        P = self.P
        PHt = P @ H.T
        S = H @ PHt + Rm
        K = PHt @ np.linalg.inv(S)
        dx = K @ innov
        IKH = np.eye(15) - K @ H
        self.P = IKH @ P @ IKH.T + K @ Rm @ K.T  # Joseph form: stays symmetric positive definite
        self._inject(dx)

    def _inject(self, dx) -> None:
        dx = dx.tolist()  # plain floats: numpy scalars would slow every 250 Hz step
        for i in range(3):
            self.p[i] += dx[i]
            self.v[i] += dx[3 + i]
            self.ba[i] += dx[9 + i]
            self.bg[i] += dx[12 + i]
        tx, ty, tz = dx[6] * 0.5, dx[7] * 0.5, dx[8] * 0.5
        w, x, y, z = self.q
        # q <- exp(dtheta) (x) q   (the error is on the NED side)
        w, x, y, z = (
            w - tx * x - ty * y - tz * z,
            tx * w + x + ty * z - tz * y,
            ty * w + y + tz * x - tx * z,
            tz * w + z + tx * y - ty * x,
        )
        n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
        self.q = (w * n, x * n, y * n, z * n)


def _rotmat(q) -> np.ndarray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _skew(v) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
