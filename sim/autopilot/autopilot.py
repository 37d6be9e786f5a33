"""The autopilot as the simulator and the MAVLink endpoint see it: commander + navigator + land detector, at 50 Hz.

It runs on the state *estimate* (never on truth) and tells the flight
controller what to fly (``status.setpoint``, a :class:`sim.control.Setpoint`)
or that the motors idle on the ground / stop (``status.motors``).  Each tick:
the commander's failsafe checks, the navigator's active mode, the land
detector.  Everything it publishes is on :attr:`Autopilot.status`
(:class:`~sim.autopilot.status.VehicleStatus`); commands go to the
commander.  The few properties here keep the names tests and tools have
always read (``ap.mode``, ``ap.armed``, ``ap.statustext``, ...).
"""

from __future__ import annotations

import math

from flights.common.frames import GeoPoint
from sim.autopilot.commander import Commander
from sim.autopilot.geofence import Geofence
from sim.autopilot.items import FENCE_ITEMS, MISSION_ITEMS, RALLY_ITEMS, MissionItem
from sim.autopilot.land_detector import LandDetector, LandEvent
from sim.autopilot.navigator import MissionProgress, Navigator
from sim.autopilot.status import PX4_MODES, FlightMode, LandedState, MissionState, Motors, VehicleStatus
from sim.params import Params

_OFF, _IDLE = Motors.OFF, Motors.IDLE
_ON_GROUND = LandedState.ON_GROUND
_MISSION = FlightMode.MISSION
_LANDED = LandEvent.LANDED


class Autopilot:
    def __init__(self, params: Params, origin: GeoPoint, estimator, battery):
        self.params = params
        self.origin = origin
        self.est = estimator
        self.battery = battery
        self.status = VehicleStatus(home=origin)
        self.missions: dict[int, list[MissionItem]] = {MISSION_ITEMS: [], FENCE_ITEMS: [], RALLY_ITEMS: []}
        self.navigator = Navigator(self.status, params, origin, estimator, self.missions)
        self.geofence = Geofence(params, origin)
        self.land_detector = LandDetector(params)
        self.commander = Commander(
            self.status, params, origin, estimator, battery, self.navigator, self.geofence, self.land_detector
        )
        self.thrust_ratio = 1.0  # collective thrust / hover thrust, set by the simulator (land detector)

    # --- the 50 Hz update ------------------------------------------------------------

    def update(self, t: float, wall: float, dt: float) -> None:
        nav, st = self.navigator, self.status
        nav.t, nav.wall = t, wall
        st.gps_valid = self.est.gps_valid
        if not st.armed:
            st.motors = _OFF
            st.in_air = False
            st.landed_state = _ON_GROUND
            return
        self.commander.update()
        nav.update(dt)
        event = self.land_detector.update(
            st, t, nav.height(), self.est.v[2], self.thrust_ratio, st.mode is _MISSION and nav.mission.landing
        )
        if event is None:
            return
        if event is _LANDED:
            st.motors = _IDLE
            st.say("Landing detected")
            if st.mode is _MISSION:
                nav.mission.landed()
        else:  # DISARM: COM_DISARM_LAND after landing
            self.commander.disarm()

    # --- commands (from MAVLink) -----------------------------------------------------

    def arm(self, force: bool = False) -> tuple[bool, str]:
        return self.commander.arm(force)

    def disarm(self, force: bool = False) -> tuple[bool, str]:
        return self.commander.disarm(force)

    def arming_check(self) -> str:
        return self.commander.arming_check()

    def takeoff(self, alt_amsl: float = math.nan) -> tuple[bool, str]:
        return self.commander.takeoff(alt_amsl)

    def land(self) -> tuple[bool, str]:
        return self.commander.land()

    def rtl(self) -> tuple[bool, str]:
        return self.commander.rtl()

    def set_mode(self, mode: str) -> tuple[bool, str]:
        return self.commander.set_mode(mode)

    def reposition(self, lat: float, lon: float, alt_amsl: float, speed: float, yaw: float) -> tuple[bool, str]:
        return self.commander.reposition(lat, lon, alt_amsl, speed, yaw)

    def change_speed(self, speed: float) -> tuple[bool, str]:
        return self.commander.change_speed(speed)

    def start_mission(self, first: int = 0) -> tuple[bool, str]:
        return self.commander.start_mission(first)

    def set_mission_current(self, seq: int) -> bool:
        return self.commander.set_mission_current(seq)

    def set_mission(self, mission_type: int, items: list[MissionItem]) -> None:
        self.commander.set_mission(mission_type, items)

    def set_home_here(self) -> None:
        self.commander.set_home_here()

    def offboard_setpoint(self, position=None, velocity=None, yaw: float = math.nan) -> None:
        self.navigator.offboard.receive(position, velocity, yaw)

    def motor_failed(self, index: int) -> None:
        self.commander.motor_failed(index)

    # --- what the endpoint reports -------------------------------------------------------

    def height(self) -> float:
        """Estimated height above home, m."""
        return self.status.home_ned[2] - self.est.p[2]

    def px4_mode(self) -> tuple[int, int]:
        return PX4_MODES[self.status.mode]

    @property
    def mission_seq(self) -> int:
        return self.navigator.mission.current_seq

    def mission_current(self) -> tuple[int, int, MissionState]:
        """(current item, item count, MissionState) for MISSION_CURRENT."""
        return self.navigator.mission.current()

    # --- the names callers have always read ----------------------------------------------

    @property
    def mode(self) -> FlightMode:
        return self.status.mode

    @property
    def armed(self) -> bool:
        return self.status.armed

    @property
    def in_air(self) -> bool:
        return self.status.in_air

    @property
    def home(self) -> GeoPoint:
        return self.status.home

    @property
    def setpoint(self):
        return self.status.setpoint

    @property
    def statustext(self) -> list[tuple[int, str]]:
        return self.status.statustext

    @property
    def reached(self) -> list[int]:
        return self.status.reached

    @property
    def gcs_lost(self) -> bool:
        return self.status.gcs_lost

    @gcs_lost.setter
    def gcs_lost(self, lost: bool) -> None:
        self.status.gcs_lost = lost

    @property
    def mission_done(self) -> bool:
        return self.navigator.mission.done

    @property
    def exec(self) -> MissionProgress:
        """Progress through the mission (``exec.seq`` is the current item)."""
        return self.navigator.mission.progress
