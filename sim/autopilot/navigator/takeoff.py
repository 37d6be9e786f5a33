"""TAKEOFF (AUTO.TAKEOFF): climb straight up to the target height, then hold there.

The commander sets :attr:`TakeoffMode.target_d` (MIS_TAKEOFF_ALT above home,
or the NAV_TAKEOFF command's altitude) before entering the mode.  Within
0.3 m of it the vehicle says "Takeoff complete" and holds the takeoff point
(HOLD without a new capture).
"""

from __future__ import annotations

from sim.autopilot.navigator.navigator_mode import NavigatorMode
from sim.autopilot.status import FlightMode, LandedState
from sim.control import Setpoint

_TAKEOFF = LandedState.TAKEOFF
_HOLD = FlightMode.HOLD


class TakeoffMode(NavigatorMode):
    def __init__(self, nav):
        super().__init__(nav)
        self.target_d = 0.0  # local NED down of the takeoff height, m

    def on_activation(self) -> None:
        nav, p = self.nav, self.est.p
        nav.hold_pos = (p[0], p[1], self.target_d)
        nav.hold_yaw = self.est.yaw()

    def on_active(self, dt: float) -> Setpoint:
        nav = self.nav
        sp = nav.new_setpoint()
        sp.position, sp.yaw = nav.hold_pos, nav.hold_yaw
        self.status.landed_state = _TAKEOFF
        if abs(self.est.p[2] - self.target_d) < 0.3:
            self.status.say("Takeoff complete")
            nav.switch(_HOLD)  # hold the takeoff point
        return sp
