"""RTL (AUTO.RTL): climb, fly to home or the nearest rally point, descend, wait, land — PX4's return, simplified.

On entry the destination is chosen: home, or an uploaded rally point
(mission type 2) nearer to the vehicle.  Then, phase by phase:

* CLIMB to RTL_RETURN_ALT above home (or stay higher), skipped within 5 m of
  the destination;
* RETURN at that height, facing the destination, until within 1 m;
* DESCEND to RTL_DESCEND_ALT (never climbing for it);
* DELAY RTL_LAND_DELAY s there (negative: hover for ever);
* LAND as the LAND mode does.
"""

from __future__ import annotations

import math
from enum import Enum

from sim.autopilot.items import item_north_east
from sim.autopilot.navigator.land import descend
from sim.autopilot.navigator.navigator_mode import NavigatorMode
from sim.autopilot.status import Motors
from sim.control import Setpoint

_FLY = Motors.FLY


class RtlPhase(Enum):
    CLIMB = "climb"
    RETURN = "return"
    DESCEND = "descend"
    DELAY = "delay"
    LAND = "land"


_CLIMB, _RETURN, _DESCEND, _DELAY, _LAND = (
    RtlPhase.CLIMB,
    RtlPhase.RETURN,
    RtlPhase.DESCEND,
    RtlPhase.DELAY,
    RtlPhase.LAND,
)


class RtlMode(NavigatorMode):
    def __init__(self, nav):
        super().__init__(nav)
        self.phase = _LAND
        self.destination: tuple[float, float] = (0.0, 0.0)  # north, east
        self.return_d = 0.0  # local NED down of the return leg (the climb's target)
        self.delay_since = 0.0  # sim time the DELAY phase began

    def on_activation(self) -> None:
        self.phase = _CLIMB
        self.destination = self.closest_safe_point()

    def closest_safe_point(self) -> tuple[float, float]:
        """Home or the nearest uploaded rally point (north, east), as PX4's RTL picks its destination."""
        nav, p = self.nav, self.est.p
        home = self.status.home_ned
        best = (home[0], home[1])
        for it in nav.missions[2]:
            n, e = item_north_east(it, nav.origin)
            if math.hypot(n - p[0], e - p[1]) < math.hypot(best[0] - p[0], best[1] - p[1]):
                best = (n, e)
        return best

    def on_active(self, dt: float) -> Setpoint:
        nav, est, P = self.nav, self.est, self.params
        sp = nav.new_setpoint()
        p = est.p
        hn, he = self.destination
        hd = self.status.home_ned[2]
        dist = math.hypot(p[0] - hn, p[1] - he)
        if self.phase is _CLIMB:
            if dist < 5.0:
                self.phase = _DESCEND
            else:
                ret_d = hd - max(P["RTL_RETURN_ALT"], nav.height())
                sp.position, sp.yaw = (p[0], p[1], ret_d), est.yaw()
                self.return_d = ret_d
                if abs(p[2] - ret_d) < 1.0:
                    self.phase = _RETURN
                    self.status.say("RTL: climbed, returning")
                nav.hold_pos = (p[0], p[1], ret_d)
                return sp
        if self.phase is _RETURN:
            sp.position = (hn, he, self.return_d)
            sp.yaw = math.atan2(he - p[1], hn - p[0]) if dist > 2.0 else est.yaw()
            if dist < 1.0:
                self.phase = _DESCEND
            return sp
        if self.phase is _DESCEND:
            target_d = max(hd - P["RTL_DESCEND_ALT"], p[2])  # down to RTL_DESCEND_ALT, never up
            if nav.height() <= P["RTL_DESCEND_ALT"] + 0.5:
                self.phase = _DELAY
                self.delay_since = nav.t
            else:
                sp.position, sp.yaw = (hn, he, target_d), est.yaw()
                return sp
        if self.phase is _DELAY:
            delay = P["RTL_LAND_DELAY"]
            if delay < 0 or nav.t - self.delay_since < delay:
                sp.position, sp.yaw = (hn, he, p[2]), est.yaw()
                return sp
            self.phase = _LAND
            nav.hold_pos = (hn, he, p[2])
            nav.hold_yaw = est.yaw()
        return descend(nav, sp)

    def idles_on_ground(self) -> bool:
        return self.status.motors is not _FLY
