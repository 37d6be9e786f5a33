"""A small PX4 commander + navigator: arming, modes, missions, failsafes -> a position/velocity setpoint.

It runs at 50 Hz of sim time on the state *estimate* (never on truth) and
tells the flight controller what to fly (:class:`sim.control.Setpoint`), or
that the motors idle on the ground / stop.

Modes and their PX4 custom-mode encoding (``(main << 16) | (sub << 24)``):
HOLD = AUTO.LOITER, MISSION = AUTO.MISSION, RTL = AUTO.RTL, LAND = AUTO.LAND
(also used for the GPS-loss descent, as PX4's "Descend" reports it), TAKEOFF
= AUTO.TAKEOFF, OFFBOARD, POSCTL (holds position: there are no sticks).

Mission execution (PX4's navigator behaviour, simplified):
NAV_TAKEOFF climbs vertically; NAV_WAYPOINT flies there at the mission speed
(MPC_XY_CRUISE or the last DO_CHANGE_SPEED) facing the direction of travel,
is reached inside its acceptance radius (param2, else NAV_ACC_RAD) and
NAV_MC_ALT_RAD, then holds param1 seconds; NAV_LOITER_TIME holds param1 s at
its position; NAV_DELAY holds param1 s where it is; NAV_LOITER_UNLIM holds
forever; NAV_LAND lands (at its lat/lon if given); NAV_RETURN_TO_LAUNCH
switches to RTL; DO_JUMP repeats.  Camera/gimbal/ROI items are accepted and
skipped (the sim camera is fixed).  When the mission ends the vehicle holds.
Starting a mission on the ground takes off to MIS_TAKEOFF_ALT first.

Failsafes: GCS link loss (NAV_DLL_ACT after COM_DL_LOSS_T without a GCS
heartbeat, wall clock, because heartbeats are on wall time); battery
(COM_LOW_BAT_ACT at BAT_LOW_THR / BAT_CRIT_THR); geofence (GF_ACTION on an
uploaded fence or GF_MAX_HOR/VER_DIST); GPS loss (descend and land);
motor failure (COM_ACT_FAIL_ACT, the mixer re-allocates around the motor).
RTL climbs to RTL_RETURN_ALT (unless within 5 m of its destination), flies to
home or the nearest uploaded rally point, descends to RTL_DESCEND_ALT, waits
RTL_LAND_DELAY and lands.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from flights.common.frames import GeoPoint, geodetic_to_ned, ned_to_geodetic
from sim.control import Setpoint
from sim.params import Params

# PX4 custom modes: name -> (main, sub)
PX4_MODES = {
    "POSCTL": (3, 0),
    "ALTCTL": (2, 0),
    "OFFBOARD": (6, 0),
    "TAKEOFF": (4, 2),
    "HOLD": (4, 3),
    "MISSION": (4, 4),
    "RTL": (4, 5),
    "LAND": (4, 6),
}
MODE_BY_PX4 = {v: k for k, v in PX4_MODES.items()}

# MAVLink commands the mission executor understands.
NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RTL, NAV_LAND, NAV_TAKEOFF = 16, 17, 19, 20, 21, 22
NAV_SPLINE_WAYPOINT, NAV_DELAY = 82, 93
DO_JUMP, DO_CHANGE_SPEED, CONDITION_DELAY, CONDITION_YAW = 177, 178, 112, 115
# Accepted in missions and skipped: ROI, camera, gimbal, land-start marker, video.
SKIPPED_COMMANDS = {189, 195, 196, 197, 201, 203, 205, 206, 214, 1000, 1001, 2000, 2001, 2003, 2004, 2500, 2501, 530}
MISSION_COMMANDS = {
    NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RTL, NAV_LAND, NAV_TAKEOFF, NAV_SPLINE_WAYPOINT,
    NAV_DELAY, DO_JUMP, DO_CHANGE_SPEED, CONDITION_DELAY, CONDITION_YAW,
} | SKIPPED_COMMANDS  # fmt: skip
FENCE_COMMANDS = {5001, 5002, 5003, 5004}  # polygon vertex incl/excl, circle incl/excl
RALLY_COMMANDS = {5100}
GLOBAL_FRAMES = {0, 5}  # z is AMSL
RELATIVE_FRAMES = {3, 6, 10, 11}  # z above home (terrain frames too: the sim's ground is flat)
MISSION_FRAMES = GLOBAL_FRAMES | RELATIVE_FRAMES | {2}  # 2 = MAV_FRAME_MISSION (no position)


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT, exactly as uploaded (so a download returns it bit for bit)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = 0


@dataclass
class _Exec:
    """Progress through the current mission item."""

    seq: int = 0
    phase: str = "go"  # go | hold | done
    hold_until: float = 0.0
    target: tuple[float, float, float] | None = None
    jumps: dict = field(default_factory=dict)


class Autopilot:
    def __init__(self, params: Params, origin: GeoPoint, estimator, battery):
        self.params = params
        self.origin = origin
        self.est = estimator
        self.battery = battery
        self.armed = False
        self.mode = "HOLD"
        self.in_air = False
        self.landed_state = 1  # MAV_LANDED_STATE: 1 on ground, 2 in air, 3 takeoff, 4 landing
        self.home = origin  # set again at arming
        self.home_ned = (0.0, 0.0, 0.0)
        self.home_changed = True
        self.setpoint = Setpoint()
        self.motors = "off"  # off | idle | fly
        self.missions: dict[int, list[MissionItem]] = {0: [], 1: [], 2: []}
        self.exec = _Exec()
        self.mission_done = False
        self.mission_speed: float | None = None
        self._reposition_speed: float | None = None
        self.statustext: list[tuple[int, str]] = []  # (MAV_SEVERITY, text) for the endpoint to send
        self.reached: list[int] = []  # MISSION_ITEM_REACHED seqs to send
        self.t = 0.0
        self.wall = 0.0
        self.gcs_lost = False
        self._gcs_lost_handled = False
        self.failed_motors: set[int] = set()
        self.battery_level = 0  # 0 ok, 1 low, 2 critical (each failsafe fires once)
        self.thrust_ratio = 1.0  # collective thrust / hover thrust, set by the simulator (land detector)
        self.fence_breached = False
        self._gps_lost_handled = False
        self._hold_pos = (0.0, 0.0, 0.0)
        self._hold_yaw = 0.0
        self._rtl_phase = ""
        self._rtl_t = 0.0
        self._land_since = None
        self._landed_at = None
        self._takeoff_target = 0.0
        self._offboard: dict | None = None
        self._offboard_wall = -1e9
        self._fence_shapes = None

    # --- helpers ---------------------------------------------------------------

    def say(self, text: str, severity: int = 6) -> None:
        """Queue a STATUSTEXT (MAV_SEVERITY: 2 critical, 4 warning, 6 info)."""
        self.statustext.append((severity, text[:50]))

    def height(self) -> float:
        """Estimated height above home, m."""
        return self.home_ned[2] - self.est.p[2]

    def px4_mode(self) -> tuple[int, int]:
        return PX4_MODES[self.mode]

    def _enter(self, mode: str, reason: str = "") -> None:
        if mode == self.mode and mode not in ("HOLD",):
            return
        p = self.est.p
        if mode in ("HOLD", "POSCTL"):
            self._reposition_speed = None
            self._hold_pos = (p[0], p[1], p[2]) if self.in_air else self._hold_pos
            self._hold_yaw = self.est.yaw()
        if mode == "RTL":
            self._rtl_phase = "climb"
            self._rtl_dest = self._closest_safe_point()
        if mode == "LAND":
            self._hold_pos = (p[0], p[1], p[2])
            self._hold_yaw = self.est.yaw()
        self.mode = mode
        if reason:
            self.say(reason, 4)

    def to_ned(self, item: MissionItem) -> tuple[float, float, float] | None:
        """Local NED of a positional item (None when it has no position: lat = lon = 0)."""
        if item.frame == 2 or (item.x == 0 and item.y == 0):
            return None
        lat, lon = item.x * 1e-7, item.y * 1e-7
        if item.frame in GLOBAL_FRAMES:
            alt = item.z
        else:
            alt = self.home.alt + item.z
        n, e, d = geodetic_to_ned(lat, lon, alt, self.origin)
        return float(n), float(e), float(d)

    # --- commands (from MAVLink) ------------------------------------------------

    def arm(self, force: bool = False) -> tuple[bool, str]:
        if self.armed:
            return True, ""
        if not force:
            reason = self.arming_check()
            if reason:
                self.say(f"Arming denied: {reason}", 2)
                return False, reason
        self.armed = True
        self.motors = "idle"
        p = self.est.p
        self.home_ned = (p[0], p[1], p[2])
        lat, lon, alt = ned_to_geodetic(p[0], p[1], p[2], self.origin)
        self.home = GeoPoint(float(lat), float(lon), float(alt))
        self.home_changed = True
        self._land_since = self._landed_at = None
        self.battery_level = 0
        self.fence_breached = self._gps_lost_handled = self._gcs_lost_handled = False
        self.say("Armed by external command", 6)
        if self.mode == "MISSION":
            self._start_mission_exec()
        return True, ""

    def arming_check(self) -> str:
        if not self.est.initialised or not self.est.gps_valid:
            return "no GPS position estimate"
        if self.battery.remaining < self.params["BAT_CRIT_THR"]:
            return "battery critically low"
        if self.failed_motors:
            return "motor failure"
        if self.mode in ("RTL", "LAND"):
            return f"arming not allowed in {self.mode}"
        if self.mode == "OFFBOARD" and self._offboard is None:
            return "no offboard setpoint"
        if self.mode == "MISSION" and not self.missions[0]:
            return "no mission"
        return ""

    def disarm(self, force: bool = False) -> tuple[bool, str]:
        if not self.armed:
            return True, ""
        if self.in_air and not force:
            return False, "in air"
        self.armed = False
        self.motors = "off"
        self.in_air = False
        self.landed_state = 1
        if self.mode in ("LAND", "RTL", "TAKEOFF") or (self.mode == "MISSION" and self.mission_done):
            self.mode = "HOLD"  # arming again must not start a finished mission over by itself
        self.say("Disarmed", 6)
        return True, ""

    def takeoff(self, alt_amsl: float = math.nan) -> tuple[bool, str]:
        if not self.armed:
            return False, "disarmed"
        if self.est.gps_valid is False:
            return False, "no GPS"
        rel = self.params["MIS_TAKEOFF_ALT"] if math.isnan(alt_amsl) else alt_amsl - self.home.alt
        if rel < 0.5:
            return False, "takeoff altitude below home"
        self._takeoff_target = self.home_ned[2] - rel
        p = self.est.p
        self._hold_pos = (p[0], p[1], self._takeoff_target)
        self._hold_yaw = self.est.yaw()
        self.mode = "TAKEOFF"
        return True, ""

    def land(self) -> tuple[bool, str]:
        if not self.armed:
            return False, "disarmed"
        self._enter("LAND")
        return True, ""

    def rtl(self) -> tuple[bool, str]:
        if not self.armed:
            return False, "disarmed"
        if not self.est.gps_valid:
            return False, "no GPS"
        self._enter("RTL")
        return True, ""

    def set_mode(self, mode: str) -> tuple[bool, str]:
        if mode not in PX4_MODES:
            return False, "unsupported mode"
        if mode == "TAKEOFF":
            return self.takeoff()
        if mode == "RTL":
            return self.rtl()
        if mode == "LAND":
            return self.land() if self.armed else (True, "")
        if mode == "OFFBOARD" and (self._offboard is None or self.wall - self._offboard_wall > 1.0):
            return False, "no offboard setpoint stream"
        if mode == "MISSION":
            if not self.missions[0]:
                return False, "no mission"
            self.mode = "MISSION"
            self._start_mission_exec()
            return True, ""
        self._enter(mode)
        return True, ""

    def reposition(self, lat: float, lon: float, alt_amsl: float, speed: float, yaw: float) -> tuple[bool, str]:
        """DO_REPOSITION: fly to a point and hold there (NaN fields keep the current value)."""
        if not self.armed or not self.in_air:
            return False, "not flying"
        p = list(self._hold_pos if self.mode == "HOLD" else self.est.p)
        if not (math.isnan(lat) or math.isnan(lon)):
            n, e, _ = geodetic_to_ned(lat, lon, self.origin.alt, self.origin)
            p[0], p[1] = float(n), float(e)
        if not math.isnan(alt_amsl):
            p[2] = -(alt_amsl - self.origin.alt)
        self.mode = "HOLD"
        self._hold_pos = tuple(p)
        if not math.isnan(yaw):
            self._hold_yaw = math.radians(yaw)
        self._reposition_speed = speed if speed > 0 else None  # for this reposition only, as in PX4
        return True, ""

    def change_speed(self, speed: float) -> tuple[bool, str]:
        if not (0 < speed <= self.params["MPC_XY_VEL_MAX"]):
            return False, "speed out of range"
        self.mission_speed = speed
        return True, ""

    def start_mission(self, first: int = 0) -> tuple[bool, str]:
        items = self.missions[0]
        if not items or not 0 <= first < len(items):
            return False, "no mission"
        self.exec = _Exec(seq=first)
        self.mission_done = False
        self.mode = "MISSION"
        self._start_mission_exec(keep_seq=True)
        return True, ""

    def set_mission_current(self, seq: int) -> bool:
        if not 0 <= seq < len(self.missions[0]):
            return False
        self.exec = _Exec(seq=seq)
        self.mission_done = False
        return True

    def offboard_setpoint(self, position=None, velocity=None, yaw=math.nan) -> None:
        self._offboard = {"position": position, "velocity": velocity, "yaw": yaw}
        self._offboard_wall = self.wall

    def set_mission(self, mission_type: int, items: list[MissionItem]) -> None:
        self.missions[mission_type] = list(items)
        if mission_type == 0:
            self.exec = _Exec()
            self.mission_done = False
            if self.mode == "MISSION" and not items:
                self._enter("HOLD")
        if mission_type == 1:
            self._fence_shapes = None

    def motor_failed(self, index: int) -> None:
        """ESC telemetry says motor ``index`` (0..7) stopped."""
        if index in self.failed_motors:
            return
        self.failed_motors.add(index)
        self.say(f"Motor {index + 1} failure detected", 2)
        act = self.params["COM_ACT_FAIL_ACT"]
        if self.in_air:
            if act == 1:
                self._enter("HOLD", "Motor failure: holding")
            elif act == 2:
                self._enter("LAND", "Motor failure: landing")
            elif act == 3:
                self._enter("RTL", "Motor failure: returning")

    # --- the 50 Hz update ------------------------------------------------------

    def update(self, t: float, wall: float, dt: float) -> None:
        self.t, self.wall = t, wall
        if not self.armed:
            self.motors = "off"
            self.in_air = False
            self.landed_state = 1
            return
        self._commander()
        self._navigate(dt)
        self._detect_landing(dt)

    def _commander(self) -> None:
        P = self.params
        est = self.est
        if not self.in_air:
            return
        # GPS loss -> descend
        if not est.gps_valid and not self._gps_lost_handled:
            self._gps_lost_handled = True
            self._enter("LAND", "GPS lost: descending to land")
        # GCS link loss
        if self.gcs_lost and not self._gcs_lost_handled:
            self._gcs_lost_handled = True
            act = P["NAV_DLL_ACT"]
            self.say("Connection to ground station lost", 4)
            if act == 1:
                self._enter("HOLD", "Failsafe: holding")
            elif act == 2 and est.gps_valid:
                self._enter("RTL", "Failsafe: returning to launch")
            elif act in (2, 3):
                self._enter("LAND", "Failsafe: landing")
        if not self.gcs_lost:
            self._gcs_lost_handled = False
        # battery
        rem = self.battery.remaining
        act = P["COM_LOW_BAT_ACT"]
        if rem < P["BAT_CRIT_THR"] and self.battery_level < 2:
            self.battery_level = 2
            self.say(f"Critical battery level ({rem * 100:.0f}%)", 2)
            if act in (2, 3):
                self._enter("LAND", "Failsafe: landing (battery)")
            elif act == 1 and self.mode != "LAND":
                self._enter("RTL", "Failsafe: returning (battery)")
        elif rem < P["BAT_LOW_THR"] and self.battery_level < 1:
            self.battery_level = 1
            self.say(f"Low battery level ({rem * 100:.0f}%)", 4)
            if act in (1, 3) and self.mode != "LAND" and est.gps_valid:
                self._enter("RTL", "Failsafe: returning (battery)")
            elif act == 2:
                self._enter("LAND", "Failsafe: landing (battery)")
        # geofence
        breached = self._fence_breach()
        if breached and not self.fence_breached:
            act = P["GF_ACTION"]
            self.say("Geofence breached", 4)
            if act == 2:
                self._enter("HOLD")
            elif act == 3 and self.mode not in ("RTL", "LAND"):
                self._enter("RTL", "Failsafe: returning (geofence)")
            elif act == 5:
                self._enter("LAND", "Failsafe: landing (geofence)")
        self.fence_breached = breached

    def _fence_breach(self) -> bool:
        P = self.params
        p = self.est.p
        dn, de = p[0] - self.home_ned[0], p[1] - self.home_ned[1]
        if P["GF_MAX_HOR_DIST"] > 0 and math.hypot(dn, de) > P["GF_MAX_HOR_DIST"]:
            return True
        if P["GF_MAX_VER_DIST"] > 0 and self.height() > P["GF_MAX_VER_DIST"]:
            return True
        fence = self.missions[1]
        if not fence:
            return False
        if self._fence_shapes is None:
            self._fence_shapes = self._build_fence(fence)
        from shapely.geometry import Point

        pt = Point(p[0], p[1])
        inclusions, exclusions = self._fence_shapes
        if inclusions and not any(s.contains(pt) for s in inclusions):
            return True
        return any(s.contains(pt) for s in exclusions)

    def _build_fence(self, items: list[MissionItem]):
        from shapely.geometry import Point, Polygon

        inclusions, exclusions = [], []
        i = 0
        while i < len(items):
            it = items[i]
            n, e, _ = geodetic_to_ned(it.x * 1e-7, it.y * 1e-7, self.origin.alt, self.origin)
            if it.command in (5003, 5004):
                (inclusions if it.command == 5003 else exclusions).append(Point(float(n), float(e)).buffer(it.param1))
                i += 1
                continue
            count = max(int(it.param1), 1)
            verts = []
            for v in items[i : i + count]:
                vn, ve, _ = geodetic_to_ned(v.x * 1e-7, v.y * 1e-7, self.origin.alt, self.origin)
                verts.append((float(vn), float(ve)))
            if len(verts) >= 3:
                (inclusions if it.command == 5001 else exclusions).append(Polygon(verts))
            i += count
        return inclusions, exclusions

    # --- navigator -------------------------------------------------------------

    def _speeds(self, sp: Setpoint, cruise: float | None = None) -> Setpoint:
        P = self.params
        sp.speed_xy = min(cruise or P["MPC_XY_CRUISE"], P["MPC_XY_VEL_MAX"])
        sp.speed_up = P["MPC_Z_VEL_MAX_UP"]
        sp.speed_down = P["MPC_Z_VEL_MAX_DN"]
        return sp

    def _navigate(self, dt: float) -> None:
        est = self.est
        mode = self.mode
        p = est.p
        if not self.in_air and mode in ("HOLD", "POSCTL", "LAND", "RTL") and self.motors != "fly":
            self.motors = "idle"  # armed on the ground: spin at idle until told to take off
            return
        if mode == "MISSION" and self.mission_done and not self.in_air:
            self.motors = "idle"
            return
        self.motors = "fly"
        sp = self._speeds(Setpoint())
        if mode in ("HOLD", "POSCTL", "ALTCTL"):
            sp.position, sp.yaw = self._hold_pos, self._hold_yaw
            speed = self._reposition_speed or self.mission_speed
            if speed:
                sp.speed_xy = min(speed, self.params["MPC_XY_VEL_MAX"])
        elif mode == "TAKEOFF":
            sp.position, sp.yaw = self._hold_pos, self._hold_yaw
            self.landed_state = 3
            if abs(p[2] - self._takeoff_target) < 0.3:
                self.say("Takeoff complete", 6)
                self.mode = "HOLD"
        elif mode == "LAND":
            self._land_setpoint(sp)
        elif mode == "RTL":
            self._rtl(sp)
        elif mode == "MISSION":
            self._mission(sp)
        elif mode == "OFFBOARD":
            self._offboard_sp(sp)
        self.setpoint = sp

    def _land_setpoint(self, sp: Setpoint) -> None:
        P = self.params
        h = self.height()
        a1, a2 = P["MPC_LAND_ALT1"], P["MPC_LAND_ALT2"]
        vmax, vland = P["MPC_Z_VEL_MAX_DN"], P["MPC_LAND_SPEED"]
        if h > a1:
            vz = vmax
        elif h > a2 and a1 > a2:
            vz = vland + (vmax - vland) * (h - a2) / (a1 - a2)
        else:
            vz = vland
        if self.est.gps_valid:
            sp.position = (self._hold_pos[0], self._hold_pos[1], math.nan)
        else:
            sp.position = None  # dead reckoning: hold zero velocity, nothing better to do
        sp.velocity = (0.0, 0.0, vz)
        sp.yaw = self._hold_yaw
        self.landed_state = 4

    def _closest_safe_point(self) -> tuple[float, float]:
        """Home or the nearest uploaded rally point (north, east), as PX4's RTL picks its destination."""
        p = self.est.p
        best = (self.home_ned[0], self.home_ned[1])
        for it in self.missions[2]:
            n, e, _ = geodetic_to_ned(it.x * 1e-7, it.y * 1e-7, self.origin.alt, self.origin)
            if math.hypot(n - p[0], e - p[1]) < math.hypot(best[0] - p[0], best[1] - p[1]):
                best = (float(n), float(e))
        return best

    def _rtl(self, sp: Setpoint) -> None:
        P = self.params
        p = self.est.p
        hn, he = getattr(self, "_rtl_dest", self.home_ned[:2])
        hd = self.home_ned[2]
        dist = math.hypot(p[0] - hn, p[1] - he)
        ret_d = hd - max(P["RTL_RETURN_ALT"], self.height())
        if self._rtl_phase == "climb":
            if dist < 5.0:
                self._rtl_phase = "descend"
            else:
                sp.position, sp.yaw = (p[0], p[1], ret_d), self.est.yaw()
                self._rtl_climb_d = ret_d
                if abs(p[2] - ret_d) < 1.0:
                    self._rtl_phase = "return"
                    self.say("RTL: climbed, returning", 6)
                self._hold_pos = (p[0], p[1], ret_d)
                return
        if self._rtl_phase == "return":
            d = getattr(self, "_rtl_climb_d", p[2])
            sp.position = (hn, he, d)
            sp.yaw = math.atan2(he - p[1], hn - p[0]) if dist > 2.0 else self.est.yaw()
            if dist < 1.0:
                self._rtl_phase = "descend"
            return
        if self._rtl_phase == "descend":
            target_d = max(hd - P["RTL_DESCEND_ALT"], p[2])  # down to RTL_DESCEND_ALT, never up
            if self.height() <= P["RTL_DESCEND_ALT"] + 0.5:
                self._rtl_phase = "delay"
                self._rtl_t = self.t
            else:
                sp.position, sp.yaw = (hn, he, target_d), self.est.yaw()
                return
        if self._rtl_phase == "delay":
            delay = P["RTL_LAND_DELAY"]
            if delay < 0 or self.t - self._rtl_t < delay:
                sp.position, sp.yaw = (hn, he, p[2]), self.est.yaw()
                return
            self._rtl_phase = "land"
            self._hold_pos = (hn, he, p[2])
            self._hold_yaw = self.est.yaw()
        self._land_setpoint(sp)

    def _offboard_sp(self, sp: Setpoint) -> None:
        o = self._offboard
        if o is None or self.wall - self._offboard_wall > 1.0:
            self._enter("HOLD", "Offboard setpoints lost: holding")
            sp.position, sp.yaw = self._hold_pos, self._hold_yaw
            return
        sp.speed_xy = self.params["MPC_XY_VEL_MAX"]
        if o["position"] is not None:
            sp.position = o["position"]
        if o["velocity"] is not None:
            sp.velocity = o["velocity"]
            if o["position"] is None:
                sp.position = None
        sp.yaw = o["yaw"] if not math.isnan(o["yaw"]) else self.est.yaw()

    # --- mission ----------------------------------------------------------------

    def _start_mission_exec(self, keep_seq: bool = False) -> None:
        if self.mission_done and not keep_seq:
            self.exec = _Exec()
            self.mission_done = False
        if not self.in_air and self.armed:
            # mission takeoff: climb first, then run the items
            self.exec.phase = "takeoff"
            alt = self.params["MIS_TAKEOFF_ALT"]
            items = self.missions[0]
            if items and self.exec.seq < len(items) and items[self.exec.seq].command == NAV_TAKEOFF:
                alt = max(alt, self._item_height(items[self.exec.seq]))
            p = self.est.p
            self.exec.target = (p[0], p[1], self.home_ned[2] - alt)
            self._hold_yaw = self.est.yaw()

    def _item_height(self, it: MissionItem) -> float:
        return it.z - self.home.alt if it.frame in GLOBAL_FRAMES else it.z

    def _mission(self, sp: Setpoint) -> None:
        items = self.missions[0]
        ex = self.exec
        p = self.est.p
        if self.mission_done or not items:
            sp.position, sp.yaw = self._hold_pos, self._hold_yaw
            return
        speed = self.mission_speed
        self._speeds(sp, speed)
        if ex.phase == "takeoff":
            if ex.target is None:
                self._start_mission_exec(keep_seq=True)
                if ex.phase != "takeoff" or ex.target is None:
                    return
            sp.position, sp.yaw = ex.target, self._hold_yaw
            self.landed_state = 3
            if abs(p[2] - ex.target[2]) < 0.5:
                ex.phase = "go"
                ex.target = None
                if items[ex.seq].command == NAV_TAKEOFF:
                    self._item_done(sp)
            return
        for _ in range(len(items) + 1):  # run through non-positional items in one tick
            if ex.seq >= len(items):
                self._mission_finished()
                sp.position, sp.yaw = self._hold_pos, self._hold_yaw
                return
            it = items[ex.seq]
            if not self._mission_item(it, sp):
                return

    def _mission_item(self, it: MissionItem, sp: Setpoint) -> bool:
        """Fly ``it``; True when it finished this tick and the next one should start."""
        ex = self.exec
        p = self.est.p
        P = self.params
        cmd = it.command
        if cmd == DO_CHANGE_SPEED:
            if it.param2 > 0:
                self.mission_speed = min(it.param2, P["MPC_XY_VEL_MAX"])
            elif it.param2 == -1:
                self.mission_speed = None
            return self._item_done(sp)
        if cmd == DO_JUMP:
            target, repeat = int(it.param1), int(it.param2)
            done = ex.jumps.get(it.seq, 0)
            if 0 <= target < len(self.missions[0]) and (repeat < 0 or done < repeat):
                ex.jumps[it.seq] = done + 1
                self.reached.append(it.seq)
                ex.seq, ex.phase, ex.target = target, "go", None
                return True
            return self._item_done(sp)
        if cmd in SKIPPED_COMMANDS or cmd == CONDITION_YAW:
            if cmd == CONDITION_YAW:
                self._hold_yaw = math.radians(it.param1)
            return self._item_done(sp)
        if cmd == NAV_RTL:
            self._item_done(sp, reached=False)  # PX4 sends no MISSION_ITEM_REACHED for it (MAVSDK counts on that)
            if self.exec.seq >= len(self.missions[0]):
                self.mission_done = True
            self._enter("RTL")
            return False
        if ex.target is None:
            tgt = self.to_ned(it)
            if cmd == NAV_TAKEOFF:
                tgt = (p[0], p[1], self.home_ned[2] - self._item_height(it))
            elif cmd in (NAV_DELAY, CONDITION_DELAY) or tgt is None:
                tgt = self._hold_pos if self.in_air else (p[0], p[1], p[2])
                if cmd in (NAV_LAND,):
                    tgt = (p[0], p[1], p[2])
            if cmd == NAV_LAND and tgt is not None:
                tgt = (tgt[0], tgt[1], p[2])  # fly over the point at the current height, then descend
            ex.target = tgt
            ex.phase = "go"
        tn, te, td = ex.target
        dist = math.hypot(tn - p[0], te - p[1])
        if ex.phase == "go":
            sp.position = ex.target
            if dist > 2.0:
                self._hold_yaw = math.atan2(te - p[1], tn - p[0])
            sp.yaw = self._hold_yaw if math.isnan(it.param4) or cmd != NAV_WAYPOINT else math.radians(it.param4)
            acc = it.param2 if (cmd == NAV_WAYPOINT and it.param2 > 0) else P["NAV_ACC_RAD"]
            if cmd == NAV_LAND:
                acc = 1.0
            if cmd in (NAV_DELAY, CONDITION_DELAY):
                acc = math.inf
            if dist <= acc and abs(td - p[2]) <= max(P["NAV_MC_ALT_RAD"], 0.3):
                if cmd == NAV_LAND:
                    self._hold_pos = (tn, te, p[2])
                    self._hold_yaw = self.est.yaw()
                    ex.phase = "land"
                    self.reached.append(it.seq)
                    return False
                hold = it.param1 if cmd in (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_DELAY, CONDITION_DELAY) else 0.0
                if cmd == NAV_LOITER_UNLIM:
                    hold = math.inf
                self.reached.append(it.seq)
                self._hold_pos = ex.target
                if hold > 0:
                    ex.phase = "hold"
                    ex.hold_until = self.t + hold
                else:
                    return self._item_done(sp, reached=False)
            return False
        if ex.phase == "hold":
            sp.position, sp.yaw = self._hold_pos, self._hold_yaw
            if self.t >= ex.hold_until:
                return self._item_done(sp, reached=False)
            return False
        if ex.phase == "land":
            self._land_setpoint(sp)
            return False
        return False

    def _item_done(self, sp: Setpoint, reached: bool = True) -> bool:
        ex = self.exec
        if reached:
            self.reached.append(ex.seq)
        ex.seq += 1
        ex.phase, ex.target = "go", None
        return True

    def _mission_finished(self) -> None:
        if not self.mission_done:
            self.mission_done = True
            self.say("Mission finished, loitering", 6)
            self._hold_pos = tuple(self.est.p) if self.in_air else self._hold_pos
            self._hold_yaw = self.est.yaw()

    @property
    def mission_seq(self) -> int:
        items = self.missions[0]
        return min(self.exec.seq, max(len(items) - 1, 0))

    # --- land detector -----------------------------------------------------------

    def _detect_landing(self, dt: float) -> None:
        est = self.est
        h = self.height()
        if not self.in_air:
            if self.motors == "fly" and (h > 0.5 or est.v[2] < -0.4):
                self.in_air = True
                self.landed_state = 2 if self.landed_state not in (3,) else 3
                self._landed_at = None
            elif self._landed_at is not None and self.params["COM_DISARM_LAND"] >= 0:
                if self.t - self._landed_at > self.params["COM_DISARM_LAND"]:
                    self.disarm()
            return
        if self.landed_state not in (3, 4):
            self.landed_state = 2
        descending = self.landed_state == 4 or (self.mode == "MISSION" and self.exec.phase == "land")
        thrust_low = self.thrust_ratio < 0.8
        if descending and thrust_low and abs(est.v[2]) < 0.25:
            if self._land_since is None:
                self._land_since = self.t
            elif self.t - self._land_since > 1.0:
                self.in_air = False
                self.landed_state = 1
                self.motors = "idle"
                self._landed_at = self.t
                self._land_since = None
                self.say("Landing detected", 6)
                if self.mode == "MISSION":
                    self.exec.seq = len(self.missions[0])
                    self._mission_finished()
        else:
            self._land_since = None
