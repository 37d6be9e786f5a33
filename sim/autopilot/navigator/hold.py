"""HOLD (AUTO.LOITER) and POSCTL: hold a point; DO_REPOSITION moves it.  ALTCTL keeps flying the last one.

Entering HOLD in the air captures the current position and heading.  A
mode that ends at a point of its own (a takeoff, a reached waypoint) hands
it over without a capture, as PX4 loiters at the current setpoint then.  A
reposition sets the point (NaN fields keep the current value) and, for that
reposition only, its speed.
"""

from __future__ import annotations

import math

from flights.common.frames import geodetic_to_ned
from sim.autopilot.navigator.navigator_mode import NavigatorMode
from sim.autopilot.status import FlightMode, Motors
from sim.control import Setpoint

_FLY = Motors.FLY
_HOLD = FlightMode.HOLD


class HoldMode(NavigatorMode):
    def __init__(self, nav):
        super().__init__(nav)
        self.reposition_speed: float | None = None  # a DO_REPOSITION's speed, until HOLD is entered again

    def on_activation(self) -> None:
        self.reposition_speed = None
        nav, p = self.nav, self.est.p
        if self.status.in_air:
            nav.hold_pos = (p[0], p[1], p[2])
        nav.hold_yaw = self.est.yaw()

    def on_active(self, dt: float) -> Setpoint:
        nav = self.nav
        sp = nav.new_setpoint()
        sp.position, sp.yaw = nav.hold_pos, nav.hold_yaw
        speed = self.reposition_speed or nav.mission_speed
        if speed:
            sp.speed_xy = min(speed, self.params["MPC_XY_VEL_MAX"])
        return sp

    def idles_on_ground(self) -> bool:
        return self.status.motors is not _FLY

    def reposition(self, lat: float, lon: float, alt_amsl: float, speed: float, yaw_deg: float) -> None:
        """Move the hold point (the navigator switches to HOLD); NaN fields keep the current value."""
        nav = self.nav
        p = list(nav.hold_pos if self.status.mode == _HOLD else self.est.p)
        origin = nav.origin
        if not (math.isnan(lat) or math.isnan(lon)):
            n, e, _ = geodetic_to_ned(lat, lon, origin.alt, origin)
            p[0], p[1] = float(n), float(e)
        if not math.isnan(alt_amsl):
            p[2] = -(alt_amsl - origin.alt)
        nav.hold_pos = tuple(p)
        if not math.isnan(yaw_deg):
            nav.hold_yaw = math.radians(yaw_deg)
        self.reposition_speed = speed if speed > 0 else None  # for this reposition only, as in PX4


class AltitudeHoldMode(NavigatorMode):
    """ALTCTL: there are no sticks, so it flies HOLD's current point (and speed) without capturing a new one."""

    def __init__(self, nav, hold: HoldMode):
        super().__init__(nav)
        self.hold = hold

    def on_active(self, dt: float) -> Setpoint:
        return self.hold.on_active(dt)
