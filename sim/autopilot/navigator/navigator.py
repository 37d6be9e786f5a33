"""The navigator: which mode flies, mode switches, and what the modes share (the hold point, the mission speed).

As PX4's navigator: one object per mode (:mod:`hold`, :mod:`takeoff`,
:mod:`mission`, :mod:`rtl`, :mod:`land`, :mod:`offboard`), one of them
active; each 50 Hz tick the active one returns the setpoint, or, armed on
the ground in a mode that does not take off by itself, the motors idle.

Three ways into a mode:

* :meth:`Navigator.enter` — a mode request or a failsafe: does nothing when
  already in that mode (HOLD excepted: entering it again captures the
  current position), else runs the mode's ``on_activation()``;
* :meth:`Navigator.activate` — always runs ``on_activation()`` (TAKEOFF,
  MISSION, whose commands carry what to do);
* :meth:`Navigator.switch` — no activation: the mode takes over what the
  last one left in :attr:`hold_pos` / :attr:`hold_yaw` (a finished
  takeoff holds its point; a reposition has just set one; disarming).
"""

from __future__ import annotations

from flights.common.frames import GeoPoint
from sim.autopilot.navigator.hold import AltitudeHoldMode, HoldMode
from sim.autopilot.navigator.land import LandMode
from sim.autopilot.navigator.mission import MissionMode
from sim.autopilot.navigator.navigator_mode import NavigatorMode
from sim.autopilot.navigator.offboard import OffboardMode
from sim.autopilot.navigator.rtl import RtlMode
from sim.autopilot.navigator.takeoff import TakeoffMode
from sim.autopilot.status import FlightMode, Motors, Severity, VehicleStatus
from sim.control import Setpoint

_IDLE, _FLY = Motors.IDLE, Motors.FLY
_HOLD = FlightMode.HOLD
_WARNING = Severity.WARNING


class Navigator:
    def __init__(self, status: VehicleStatus, params, origin: GeoPoint, est, missions: dict):
        self.status = status
        self.params = params
        self.origin = origin
        self.est = est
        self.missions = missions  # MAV_MISSION_TYPE -> items (items.MISSION_ITEMS, ...), shared with the commander
        self.t = 0.0  # sim time of the current tick, s
        self.wall = 0.0  # wall time of the current tick, s
        # What the modes hand to one another (PX4's current position setpoint):
        self.hold_pos: tuple[float, float, float] = (0.0, 0.0, 0.0)  # local NED to hold
        self.hold_yaw = 0.0
        self.mission_speed: float | None = None  # DO_CHANGE_SPEED (command or item); None: MPC_XY_CRUISE
        self.hold = HoldMode(self)
        self.takeoff = TakeoffMode(self)
        self.mission = MissionMode(self)
        self.rtl = RtlMode(self)
        self.land = LandMode(self)
        self.offboard = OffboardMode(self)
        self.modes: dict[FlightMode, NavigatorMode] = {
            FlightMode.HOLD: self.hold,
            FlightMode.POSCTL: self.hold,
            FlightMode.ALTCTL: AltitudeHoldMode(self, self.hold),
            FlightMode.TAKEOFF: self.takeoff,
            FlightMode.MISSION: self.mission,
            FlightMode.RTL: self.rtl,
            FlightMode.LAND: self.land,
            FlightMode.OFFBOARD: self.offboard,
        }
        self.active: NavigatorMode = self.modes[status.mode]

    def height(self) -> float:
        """Estimated height above home, m."""
        return self.status.home_ned[2] - self.est.p[2]

    def new_setpoint(self, cruise: float | None = None) -> Setpoint:
        """A setpoint with the speed limits: ``cruise`` (else MPC_XY_CRUISE) horizontally, at most MPC_XY_VEL_MAX."""
        P = self.params
        sp = Setpoint()
        sp.speed_xy = min(cruise or P["MPC_XY_CRUISE"], P["MPC_XY_VEL_MAX"])
        sp.speed_up = P["MPC_Z_VEL_MAX_UP"]
        sp.speed_down = P["MPC_Z_VEL_MAX_DN"]
        return sp

    # --- mode switches -------------------------------------------------------------

    def enter(self, mode: FlightMode, reason: str = "") -> None:
        """Switch to ``mode`` for a request or a failsafe, saying ``reason`` (a warning) if given."""
        if mode == self.status.mode and mode != _HOLD:
            return
        self.modes[mode].on_activation()
        self.switch(mode)
        if reason:
            self.status.say(reason, _WARNING)

    def activate(self, mode: FlightMode) -> None:
        """Switch to ``mode`` and run its activation even when already in it."""
        self.modes[mode].on_activation()
        self.switch(mode)

    def switch(self, mode: FlightMode) -> None:
        """Make ``mode`` the active one without activating it."""
        self.status.mode = mode
        self.active = self.modes[mode]

    # --- the 50 Hz update ----------------------------------------------------------

    def update(self, dt: float) -> None:
        st = self.status
        mode = self.active
        if not st.in_air and mode.idles_on_ground():
            st.motors = _IDLE  # armed on the ground: spin at idle until told to take off
            return
        st.motors = _FLY
        st.setpoint = mode.on_active(dt)
