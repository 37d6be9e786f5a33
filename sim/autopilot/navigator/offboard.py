"""OFFBOARD: fly the position and/or velocity a companion computer streams (SET_POSITION_TARGET_LOCAL_NED).

A setpoint older than 1 s (wall clock, as the stream is) means the stream
is lost: the vehicle says so and holds where it is, as PX4's offboard
failsafe does.  Velocity without a position is velocity control; a NaN yaw
keeps the current heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim.autopilot.navigator.navigator_mode import NavigatorMode
from sim.autopilot.status import FlightMode
from sim.control import Setpoint

_HOLD = FlightMode.HOLD
STREAM_TIMEOUT_S = 1.0


@dataclass(frozen=True)
class OffboardSetpoint:
    position: tuple[float, float, float] | None
    velocity: tuple[float, float, float] | None
    yaw: float  # rad, NaN: keep the heading


class OffboardMode(NavigatorMode):
    def __init__(self, nav):
        super().__init__(nav)
        self.setpoint: OffboardSetpoint | None = None  # the latest one received
        self.received_wall = -1e9  # the navigator's wall time when it came

    def receive(self, position=None, velocity=None, yaw: float = math.nan) -> None:
        self.setpoint = OffboardSetpoint(position, velocity, yaw)
        self.received_wall = self.nav.wall

    def streaming(self) -> bool:
        """Whether a setpoint came within the last second."""
        return self.setpoint is not None and not self.nav.wall - self.received_wall > STREAM_TIMEOUT_S

    def on_active(self, dt: float) -> Setpoint:
        nav = self.nav
        sp = nav.new_setpoint()
        o = self.setpoint
        if not self.streaming():
            nav.enter(_HOLD, "Offboard setpoints lost: holding")
            sp.position, sp.yaw = nav.hold_pos, nav.hold_yaw
            return sp
        sp.speed_xy = self.params["MPC_XY_VEL_MAX"]
        if o.position is not None:
            sp.position = o.position
        if o.velocity is not None:
            sp.velocity = o.velocity
            if o.position is None:
                sp.position = None
        sp.yaw = o.yaw if not math.isnan(o.yaw) else self.est.yaw()
        return sp
