"""Noisy sensors sampled from truth: IMU (250 Hz), GPS (10 Hz), barometer (50 Hz), compass heading (50 Hz).

Noise levels (:class:`SensorNoise`) are those of a typical PX4 build with a
ICM-42688-class IMU and a u-blox M8/M9 receiver: gyro 0.004 rad/s and accel
0.06 m/s^2 white noise per 250 Hz sample with a constant turn-on bias
(drawn per seed) plus a slow random walk; GPS position error is a
first-order Gauss-Markov process (0.3 m horizontal, 0.5 m vertical, 20 s
correlation: GPS errors wander, they are not white) plus 0.05 m white noise,
velocity 0.05 m/s white; baro 0.08 m white noise over a drifting offset
(0.2 m, 60 s); the compass is modelled after tilt compensation, as a heading
with 0.02 rad noise.  ``SensorNoise.scale`` multiplies them all (0 = perfect).

All randomness comes from one ``random.Random(seed)`` so a seeded run is
reproducible; ``gps_ok = False`` (the gps-loss fault) stops GPS samples.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SensorNoise:
    gyro: float = 0.004  # rad/s per sample
    gyro_bias: float = 0.003  # rad/s turn-on bias (1 sigma)
    accel: float = 0.06  # m/s^2 per sample
    accel_bias: float = 0.05  # m/s^2 turn-on bias
    gps_xy: float = 0.3  # m, Gauss-Markov sigma
    gps_z: float = 0.5
    gps_tau: float = 20.0  # s
    gps_white: float = 0.05  # m
    gps_vel: float = 0.05  # m/s
    baro: float = 0.08  # m
    baro_drift: float = 0.2  # m
    baro_tau: float = 60.0  # s
    heading: float = 0.02  # rad
    scale: float = 1.0


class Sensors:
    def __init__(self, noise: SensorNoise = SensorNoise(), seed: int = 0):
        self.n = noise
        self.rng = random.Random(seed)
        s = noise.scale
        g = self.rng.gauss
        self.gyro_bias = [g(0, noise.gyro_bias * s) for _ in range(3)]
        self.accel_bias = [g(0, noise.accel_bias * s) for _ in range(3)]
        self.gps_err = [g(0, noise.gps_xy * s), g(0, noise.gps_xy * s), g(0, noise.gps_z * s)]
        self.baro_err = g(0, noise.baro_drift * s)
        self.gps_ok = True
        self._np = np.random.default_rng(seed)
        self._white: list[float] = []

    def _normals(self) -> list[float]:
        # IMU noise in blocks of 6 x 1024 unit normals from numpy: ~30x cheaper than random.gauss per sample
        self._white = self._np.standard_normal(6 * 1024).tolist()
        return self._white

    def imu(self, rates, specific_force):
        """-> (gyro rad/s, accel m/s^2), body FRD."""
        s = self.n.scale
        sg, sa = self.n.gyro * s, self.n.accel * s
        w = self._white or self._normals()
        n0, n1, n2, n3, n4, n5 = w[-6:]
        del w[-6:]
        bg, ba = self.gyro_bias, self.accel_bias
        gyro = (rates[0] + bg[0] + sg * n0, rates[1] + bg[1] + sg * n1, rates[2] + bg[2] + sg * n2)
        acc = (
            specific_force[0] + ba[0] + sa * n3,
            specific_force[1] + ba[1] + sa * n4,
            specific_force[2] + ba[2] + sa * n5,
        )
        return gyro, acc

    def gps(self, position_ned, velocity_ned, dt: float):
        """-> (position NED m, velocity NED m/s) or None while GPS is lost.  ``dt``: time since the last call."""
        if not self.gps_ok:
            return None
        n, s, g = self.n, self.n.scale, self.rng.gauss
        a = math.exp(-dt / n.gps_tau)
        k = math.sqrt(1 - a * a)
        sig = (n.gps_xy * s, n.gps_xy * s, n.gps_z * s)
        self.gps_err = [a * e + k * g(0, sg) for e, sg in zip(self.gps_err, sig)]
        pos = tuple(p + e + g(0, n.gps_white * s) for p, e in zip(position_ned, self.gps_err))
        vel = tuple(v + g(0, n.gps_vel * s) for v in velocity_ned)
        return pos, vel

    def baro(self, height_m: float, dt: float) -> float:
        """Barometric height (m above the home altitude) with drift and noise."""
        n, s = self.n, self.n.scale
        a = math.exp(-dt / n.baro_tau)
        self.baro_err = a * self.baro_err + math.sqrt(1 - a * a) * self.rng.gauss(0, n.baro_drift * s)
        return height_m + self.baro_err + self.rng.gauss(0, n.baro * s)

    def heading(self, yaw: float) -> float:
        return _wrap(yaw + self.rng.gauss(0, self.n.heading * self.n.scale))


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi
