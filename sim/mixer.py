"""Control allocation for the octocopter: body torques + collective thrust -> eight motor commands.

The effectiveness matrix B maps normalised rotor thrusts u (0..1 of one
rotor's maximum) to [roll, pitch, yaw torque (N m), thrust (N)]; its
pseudo-inverse splits a demand into a roll/pitch part, a yaw part and a
thrust part.  Saturation is handled with PX4's priorities:

1. roll and pitch first: the thrust part is shifted up or down (along the
   thrust direction) so roll/pitch fit in [0, 1]; if even that cannot fit,
   roll/pitch are scaled down (the attitude is kept before the altitude);
2. yaw last: only as much of the yaw demand as still fits is added.

A failed motor (known from ESC telemetry, like PX4's ``CA_FAILURE_MODE``)
is removed from B and the pseudo-inverse is recomputed, so the seven
remaining rotors take over its share.  Commands are ``sqrt(u)`` because the
ESC command sets rotor speed and thrust grows with speed squared.
"""

from __future__ import annotations

import math

import numpy as np

from sim.vehicle import OCTO_X, Airframe


class Mixer:
    def __init__(self, airframe: Airframe = OCTO_X):
        self.af = airframe
        self.n = len(airframe.rotor_dir)
        self.set_failed(())

    def set_failed(self, failed) -> None:
        """Re-allocate around the motors (indices 0..7) that no longer produce thrust."""
        af = self.af
        tmax = af.thrust_max
        cq = af.k_torque / af.k_thrust
        B = np.zeros((4, self.n))
        for i, ((x, y), d) in enumerate(zip(af.rotor_xy, af.rotor_dir)):
            if i in failed:
                continue
            B[:, i] = [-y * tmax, x * tmax, d * cq * tmax, tmax]
        P = np.linalg.pinv(B)
        self.failed = frozenset(failed)
        self._p_roll = P[:, 0].tolist()
        self._p_pitch = P[:, 1].tolist()
        self._p_yaw = P[:, 2].tolist()
        self._p_thrust = P[:, 3].tolist()
        self.B = B
        dmax = max(self._p_thrust)
        # the thrust direction, largest entry 1, and its inverse on the rotors that share thrust
        self._active = [i for i, p in enumerate(self._p_thrust) if p / dmax > 1e-9]
        self._d = [p / dmax for p in self._p_thrust]
        self._dinv = [dmax / self._p_thrust[i] for i in self._active]

    def mix(self, roll: float, pitch: float, yaw: float, thrust: float) -> list[float]:
        """Torques (N m, body FRD) and collective thrust (N) -> motor commands 0..1."""
        pr, pp, py, pt = self._p_roll, self._p_pitch, self._p_yaw, self._p_thrust
        u_rp = [a * roll + b * pitch for a, b in zip(pr, pp)]
        u_t = [c * thrust for c in pt]
        u = self._fit_along_thrust(u_rp, u_t)
        k = 1.0  # the share of the yaw demand that still fits
        for i in self._active:
            y = py[i] * yaw
            if y > 1e-12:
                r = (1.0 - u[i]) / y
            elif y < -1e-12:
                r = -u[i] / y
            else:
                continue
            if r < k:
                k = r
        if k < 0.0:
            k = 0.0
        kyaw = k * yaw
        sqrt = math.sqrt
        out = []
        for ui, c in zip(u, py):
            v = ui + kyaw * c
            out.append(0.0 if v <= 0.0 else (1.0 if v >= 1.0 else sqrt(v)))
        return out

    def _fit_along_thrust(self, u_rp: list[float], u_t: list[float]) -> list[float]:
        """u_rp + u_t shifted along the thrust direction (then u_rp scaled) so every entry is in [0, 1]."""
        u = [a + b for a, b in zip(u_t, u_rp)]
        if min(u) >= 0.0 and max(u) <= 1.0:  # the common case: nothing saturates
            return u
        d, act, dinv = self._d, self._active, self._dinv
        n = self.n
        scale = 1.0
        for _ in range(12):
            u = [a + scale * b for a, b in zip(u_t, u_rp)]
            lo = max([-u[i] * k for i, k in zip(act, dinv)])  # allowed shift s along d: lo <= s <= hi
            hi = min([(1.0 - u[i]) * k for i, k in zip(act, dinv)])
            if lo <= hi:
                s = 0.0 if lo <= 0.0 <= hi else (lo if lo > 0.0 else hi)
                return u if s == 0.0 else [a + s * b for a, b in zip(u, d)]
            scale *= 0.7  # roll/pitch alone do not fit: give up some attitude authority
        return [min(max(u_t[i], 0.0), 1.0) for i in range(n)]
