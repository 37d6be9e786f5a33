"""The commander: arming and its checks, the mode requests of MAVLink commands, and the failsafes that switch modes.

Every command returns ``(accepted, reason)``.  Failsafes are checked each
50 Hz tick in the air, each firing once per event (per arming for the
battery): GPS loss (descend and land); GCS link loss (NAV_DLL_ACT after
COM_DL_LOSS_T without a GCS heartbeat, judged by the endpoint on the wall
clock, because heartbeats are on wall time); battery (COM_LOW_BAT_ACT at
BAT_LOW_THR / BAT_CRIT_THR); geofence (GF_ACTION on an uploaded fence or
GF_MAX_HOR/VER_DIST); and, when ESC telemetry reports one, a failed motor
(COM_ACT_FAIL_ACT; the mixer re-allocates around it).  What each one does
is the data of :mod:`sim.autopilot.failsafe`.
"""

from __future__ import annotations

import math

from flights.common.frames import GeoPoint, ned_to_geodetic
from sim.autopilot.failsafe import Failsafe, action_of, reaction
from sim.autopilot.geofence import Geofence
from sim.autopilot.items import FENCE_ITEMS, MISSION_ITEMS, MissionItem
from sim.autopilot.land_detector import LandDetector
from sim.autopilot.navigator import Navigator
from sim.autopilot.status import PX4_MODES, BatteryWarning, FlightMode, LandedState, Motors, Severity, VehicleStatus

HOLD, MISSION, OFFBOARD, TAKEOFF, RTL, LAND = (
    FlightMode.HOLD, FlightMode.MISSION, FlightMode.OFFBOARD, FlightMode.TAKEOFF, FlightMode.RTL, FlightMode.LAND,
)  # fmt: skip
_NO_ARMING_IN = (RTL, LAND)
_ENDS_IN_HOLD_AT_DISARM = (LAND, RTL, TAKEOFF)
_LOW, _CRITICAL = BatteryWarning.LOW, BatteryWarning.CRITICAL


class Commander:
    def __init__(
        self,
        status: VehicleStatus,
        params,
        origin: GeoPoint,
        est,
        battery,
        navigator: Navigator,
        geofence: Geofence,
        land_detector: LandDetector,
    ):
        self.status = status
        self.params = params
        self.origin = origin
        self.est = est
        self.battery = battery
        self.nav = navigator
        self.missions = navigator.missions
        self.geofence = geofence
        self.land_detector = land_detector
        self._gps_lost_handled = False
        self._gcs_lost_handled = False

    # --- arming --------------------------------------------------------------------

    def arming_check(self) -> str:
        """Why the vehicle may not arm now ("" when it may)."""
        st = self.status
        if not self.est.initialised or not self.est.gps_valid:
            return "no GPS position estimate"
        if self.battery.remaining < self.params["BAT_CRIT_THR"]:
            return "battery critically low"
        if st.failed_motors:
            return "motor failure"
        if st.mode in _NO_ARMING_IN:
            return f"arming not allowed in {st.mode}"
        if st.mode == OFFBOARD and self.nav.offboard.setpoint is None:
            return "no offboard setpoint"
        if st.mode == MISSION and not self.missions[MISSION_ITEMS]:
            return "no mission"
        return ""

    def arm(self, force: bool = False) -> tuple[bool, str]:
        st = self.status
        if st.armed:
            return True, ""
        if not force:
            reason = self.arming_check()
            if reason:
                st.say(f"Arming denied: {reason}", Severity.CRITICAL)
                return False, reason
        st.armed = True
        st.motors = Motors.IDLE
        p = self.est.p
        st.home_ned = (p[0], p[1], p[2])
        lat, lon, alt = ned_to_geodetic(p[0], p[1], p[2], self.origin)
        st.home = GeoPoint(float(lat), float(lon), float(alt))
        st.home_changed = True
        self.land_detector.reset()
        st.battery_level = BatteryWarning.NONE
        st.fence_breached = self._gps_lost_handled = self._gcs_lost_handled = False
        st.say("Armed by external command")
        if st.mode == MISSION:
            self.nav.mission.on_activation()
        return True, ""

    def disarm(self, force: bool = False) -> tuple[bool, str]:
        st = self.status
        if not st.armed:
            return True, ""
        if st.in_air and not force:
            return False, "in air"
        st.armed = False
        st.motors = Motors.OFF
        st.in_air = False
        st.landed_state = LandedState.ON_GROUND
        if st.mode in _ENDS_IN_HOLD_AT_DISARM or (st.mode == MISSION and self.nav.mission.done):
            self.nav.switch(HOLD)  # arming again must not start a finished mission over by itself
        st.say("Disarmed")
        return True, ""

    # --- mode requests -------------------------------------------------------------

    def takeoff(self, alt_amsl: float = math.nan) -> tuple[bool, str]:
        st = self.status
        if not st.armed:
            return False, "disarmed"
        if not self.est.gps_valid:
            return False, "no GPS"
        rel = self.params["MIS_TAKEOFF_ALT"] if math.isnan(alt_amsl) else alt_amsl - st.home.alt
        if rel < 0.5:
            return False, "takeoff altitude below home"
        self.nav.takeoff.target_d = st.home_ned[2] - rel
        self.nav.activate(TAKEOFF)
        return True, ""

    def land(self) -> tuple[bool, str]:
        if not self.status.armed:
            return False, "disarmed"
        self.nav.enter(LAND)
        return True, ""

    def rtl(self) -> tuple[bool, str]:
        if not self.status.armed:
            return False, "disarmed"
        if not self.est.gps_valid:
            return False, "no GPS"
        self.nav.enter(RTL)
        return True, ""

    def set_mode(self, mode: str) -> tuple[bool, str]:
        if mode not in PX4_MODES:
            return False, "unsupported mode"
        mode = FlightMode(mode)
        if mode == TAKEOFF:
            return self.takeoff()
        if mode == RTL:
            return self.rtl()
        if mode == LAND:
            return self.land() if self.status.armed else (True, "")
        if mode == OFFBOARD and not self.nav.offboard.streaming():
            return False, "no offboard setpoint stream"
        if mode == MISSION:
            if not self.missions[MISSION_ITEMS]:
                return False, "no mission"
            self.nav.activate(MISSION)
            return True, ""
        self.nav.enter(mode)
        return True, ""

    def reposition(self, lat: float, lon: float, alt_amsl: float, speed: float, yaw: float) -> tuple[bool, str]:
        """DO_REPOSITION: fly to a point and hold there (NaN fields keep the current value)."""
        st = self.status
        if not st.armed or not st.in_air:
            return False, "not flying"
        self.nav.hold.reposition(lat, lon, alt_amsl, speed, yaw)
        self.nav.switch(HOLD)
        return True, ""

    def change_speed(self, speed: float) -> tuple[bool, str]:
        if not (0 < speed <= self.params["MPC_XY_VEL_MAX"]):
            return False, "speed out of range"
        self.nav.mission_speed = speed
        return True, ""

    def start_mission(self, first: int = 0) -> tuple[bool, str]:
        items = self.missions[MISSION_ITEMS]
        if not items or not 0 <= first < len(items):
            return False, "no mission"
        self.nav.mission.reset(first)
        self.nav.activate(MISSION)
        return True, ""

    def set_mission_current(self, seq: int) -> bool:
        if not 0 <= seq < len(self.missions[MISSION_ITEMS]):
            return False
        self.nav.mission.reset(seq)
        return True

    def set_mission(self, mission_type: int, items: list[MissionItem]) -> None:
        """Store an upload (a MAV_MISSION_TYPE: mission, fence, rally points); a new mission starts from its first item."""
        self.missions[mission_type] = list(items)
        if mission_type == MISSION_ITEMS:
            self.nav.mission.reset()
            if self.status.mode == MISSION and not items:
                self.nav.enter(HOLD)
        if mission_type == FENCE_ITEMS:
            self.geofence.set_fence(self.missions[FENCE_ITEMS])

    def set_home_here(self) -> None:
        """DO_SET_HOME with param1 = 1: the local home moves to the current estimate (the geodetic home stays)."""
        self.status.home_ned = tuple(self.est.p)
        self.status.home_changed = True

    # --- failsafes -----------------------------------------------------------------

    def motor_failed(self, index: int) -> None:
        """ESC telemetry says motor ``index`` (0..7) stopped."""
        st = self.status
        if index in st.failed_motors:
            return
        st.failed_motors.add(index)
        st.say(f"Motor {index + 1} failure detected", Severity.CRITICAL)
        if st.in_air:
            self._react(Failsafe.MOTOR_FAILURE)

    def _react(self, failsafe: Failsafe) -> None:
        r = reaction(failsafe, action_of(failsafe, self.params), self.status.mode, self.est.gps_valid)
        if r is not None:
            self.nav.enter(r.mode, r.text)

    def update(self) -> None:
        """The 50 Hz failsafe checks (in the air only)."""
        st = self.status
        if not st.in_air:
            return
        P = self.params
        est = self.est
        if not est.gps_valid and not self._gps_lost_handled:
            self._gps_lost_handled = True
            self._react(Failsafe.GPS_LOSS)
        if st.gcs_lost and not self._gcs_lost_handled:
            self._gcs_lost_handled = True
            st.say("Connection to ground station lost", Severity.WARNING)
            self._react(Failsafe.LINK_LOSS)
        if not st.gcs_lost:
            self._gcs_lost_handled = False
        rem = self.battery.remaining
        if rem < P["BAT_CRIT_THR"] and st.battery_level < _CRITICAL:
            st.battery_level = _CRITICAL
            st.say(f"Critical battery level ({rem * 100:.0f}%)", Severity.CRITICAL)
            self._react(Failsafe.BATTERY_CRITICAL)
        elif rem < P["BAT_LOW_THR"] and st.battery_level < _LOW:
            st.battery_level = _LOW
            st.say(f"Low battery level ({rem * 100:.0f}%)", Severity.WARNING)
            self._react(Failsafe.BATTERY_LOW)
        breached = self.geofence.breached(est.p, st.home_ned)
        if breached and not st.fence_breached:
            st.say("Geofence breached", Severity.WARNING)
            self._react(Failsafe.GEOFENCE)
        st.fence_breached = breached
