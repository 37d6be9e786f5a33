"""LAND (AUTO.LAND): descend where the vehicle is, slowing down near the ground; also the GPS-loss descent.

The descent rate is MPC_Z_VEL_MAX_DN above MPC_LAND_ALT1, MPC_LAND_SPEED
below MPC_LAND_ALT2 and blends in between, as PX4's.  The horizontal
position is held at the point captured on entry; without GPS there is
nothing to hold and the vehicle keeps zero velocity instead (PX4's
"Descend").  :func:`descend` is the same descent for RTL's and a mission's
landing.  The land detector decides when it is down.
"""

from __future__ import annotations

import math

from sim.autopilot.navigator.navigator_mode import NavigatorMode
from sim.autopilot.status import LandedState, Motors
from sim.control import Setpoint

_FLY = Motors.FLY
_LANDING = LandedState.LANDING


def descend(nav, sp: Setpoint) -> Setpoint:
    """Fill ``sp`` with the landing descent over the navigator's hold point; the vehicle is landing."""
    P = nav.params
    h = nav.height()
    a1, a2 = P["MPC_LAND_ALT1"], P["MPC_LAND_ALT2"]
    vmax, vland = P["MPC_Z_VEL_MAX_DN"], P["MPC_LAND_SPEED"]
    if h > a1:
        vz = vmax
    elif h > a2 and a1 > a2:
        vz = vland + (vmax - vland) * (h - a2) / (a1 - a2)
    else:
        vz = vland
    if nav.est.gps_valid:
        sp.position = (nav.hold_pos[0], nav.hold_pos[1], math.nan)
    else:
        sp.position = None  # dead reckoning: hold zero velocity, nothing better to do
    sp.velocity = (0.0, 0.0, vz)
    sp.yaw = nav.hold_yaw
    nav.status.landed_state = _LANDING
    return sp


class LandMode(NavigatorMode):
    def on_activation(self) -> None:
        nav, p = self.nav, self.est.p
        nav.hold_pos = (p[0], p[1], p[2])
        nav.hold_yaw = self.est.yaw()

    def on_active(self, dt: float) -> Setpoint:
        return descend(self.nav, self.nav.new_setpoint())

    def idles_on_ground(self) -> bool:
        return self.status.motors is not _FLY
