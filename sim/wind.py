"""Wind: a steady mean wind plus Dryden-like turbulence (MIL-F-8785C low-altitude model).

``parse_wind("4@270")`` reads SPEED@DIR: speed in m/s, direction in degrees
the wind comes *from* (meteorological convention, as METARs and QGC give
it): ``4@270`` is a 4 m/s westerly that pushes the vehicle east.

Turbulence follows the low-altitude Dryden model's scales and intensities
(h = height in ft, clamped to >= 10 ft; W20 = wind at 20 ft):
L_w = h, L_u = L_v = h / (0.177 + 0.000823 h)^1.2, sigma_w = 0.1 W20,
sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4.  Each component is
a first-order Gauss-Markov process with correlation time L / V (V = airspeed,
at least the mean wind and 1 m/s, because a hovering copter sees the air
move past at the wind speed), i.e. the Dryden spectrum's first-order form
("Dryden-like": the v and w components of the real Dryden filters are
second order).  u is along the mean wind, v across, w vertical.
"""

from __future__ import annotations

import math
import random

from flights.common.errors import UserError

FT = 0.3048


def parse_wind(spec: str) -> tuple[float, float]:
    """'SPEED@DIR' -> (speed m/s, from-direction radians); UserError on anything else."""
    try:
        speed_s, dir_s = spec.split("@")
        speed, direction = float(speed_s), float(dir_s)
    except ValueError:
        raise UserError(f"--wind {spec!r}: expected SPEED@DIR, e.g. 4@270 (m/s, degrees the wind comes from)") from None
    if not (0.0 <= speed <= 30.0) or not math.isfinite(direction):
        raise UserError(f"--wind {spec!r}: speed must be 0..30 m/s and the direction a number of degrees")
    return speed, math.radians(direction % 360.0)


class Wind:
    def __init__(self, speed: float = 0.0, from_dir: float = 0.0, gusts: bool = True, seed: int = 0):
        self.speed = speed
        self.from_dir = from_dir
        self.gusts = gusts and speed > 0
        self.rng = random.Random(seed + 7919)
        self.turb = [0.0, 0.0, 0.0]  # along, across, vertical (m/s)
        self.ned = self.mean_ned()

    def mean_ned(self) -> tuple[float, float, float]:
        to = self.from_dir + math.pi  # air moves towards the opposite of where it comes from
        return self.speed * math.cos(to), self.speed * math.sin(to), 0.0

    def update(self, height_m: float, airspeed: float, dt: float) -> tuple[float, float, float]:
        """Advance the gust state; -> wind velocity NED (m/s) at the vehicle."""
        mn, me, md = self.mean_ned()
        if not self.gusts:
            self.ned = (mn, me, md)
            return self.ned
        h = max(height_m / FT, 10.0)
        k = 0.177 + 0.000823 * h
        sw = 0.1 * self.speed  # W20 ~ the given mean wind
        su = sw / k**0.4
        lw, lu = h * FT, h / k**1.2 * FT
        v = max(airspeed, self.speed, 1.0)
        for i, (sig, L) in enumerate(((su, lu), (su, lu), (sw, lw))):
            a = math.exp(-v * dt / L)
            self.turb[i] = a * self.turb[i] + math.sqrt(1 - a * a) * self.rng.gauss(0, sig)
        to = self.from_dir + math.pi
        c, s = math.cos(to), math.sin(to)
        u, w_across, w = self.turb
        self.ned = (mn + u * c - w_across * s, me + u * s + w_across * c, md + w)
        return self.ned
