"""What the sim's MAVLink endpoint says differently as PX4 or as ArduCopter: one :class:`Flavour` each.

The vehicle underneath is the same (the PX4-style commander and navigator of :mod:`sim.autopilot`); a
flavour is only how it shows on the wire, so a client written for ArduCopter meets what it expects:

================  ===============================  ==========================================================
                  PX4 (default)                    ArduCopter (``--flavour ardupilot``)
================  ===============================  ==========================================================
HEARTBEAT         MAV_AUTOPILOT_PX4                MAV_AUTOPILOT_ARDUPILOTMEGA
custom_mode       ``main << 16 | sub << 24``       the Copter mode number (pymavlink's ``mode_mapping_acm``)
modes             HOLD, MISSION, RTL, ...          LOITER, AUTO, RTL, LAND, GUIDED (takeoff, offboard-style
                                                   targets and holding on command), POSHOLD, ALT_HOLD
mission item 0    the first item                   home: uploaded and ignored, downloaded as the current home;
                                                   the items flown are 1..n
mission start     MISSION mode starts it           AUTO on the ground waits for MAV_CMD_MISSION_START, as
                                                   ArduCopter does without a throttle raise
NAV_TAKEOFF       param7 AMSL, any mode            param7 above home, in GUIDED only
STATUSTEXT        PX4's words                      ArduCopter's ("PreArm: ...", "Arming motors")
parameters        PX4 names                        ArduPilot names and units for what the sim has
                                                   (:data:`ARDUPILOT_PARAMS`: FS_GCS_ENABLE, RTL_ALT in cm, ...)
================  ===============================  ==========================================================
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink import mavutil

from sim.autopilot import MODE_BY_PX4, PX4_MODES, FlightMode

M = mavutil.mavlink
COPTER = {name: number for number, name in mavutil.mode_mapping_acm.items()}  # "AUTO" -> 3

# our mode -> the Copter mode it shows as (TAKEOFF and OFFBOARD are what GUIDED does)
_COPTER_OF_MODE = {
    FlightMode.HOLD: COPTER["LOITER"],
    FlightMode.MISSION: COPTER["AUTO"],
    FlightMode.RTL: COPTER["RTL"],
    FlightMode.LAND: COPTER["LAND"],
    FlightMode.TAKEOFF: COPTER["GUIDED"],
    FlightMode.OFFBOARD: COPTER["GUIDED"],
    FlightMode.POSCTL: COPTER["POSHOLD"],
    FlightMode.ALTCTL: COPTER["ALT_HOLD"],
}
# a requested Copter mode -> our mode (GUIDED holds until told where to go)
_MODE_OF_COPTER = {
    COPTER["LOITER"]: FlightMode.HOLD,
    COPTER["BRAKE"]: FlightMode.HOLD,
    COPTER["AUTO"]: FlightMode.MISSION,
    COPTER["RTL"]: FlightMode.RTL,
    COPTER["SMART_RTL"]: FlightMode.RTL,
    COPTER["LAND"]: FlightMode.LAND,
    COPTER["GUIDED"]: FlightMode.HOLD,
    COPTER["POSHOLD"]: FlightMode.POSCTL,
    COPTER["ALT_HOLD"]: FlightMode.ALTCTL,
}


@dataclass(frozen=True)
class ParamAlias:
    """An ArduPilot parameter shown for a sim (PX4-named) one: ``ap_value = px4_value * scale`` or a value map."""

    px4: str
    scale: float = 1.0
    values: tuple[tuple[float, float], ...] = ()  # (ArduPilot value, PX4 value) pairs, for enumerations

    def to_px4(self, v: float) -> float | None:
        if self.values:
            return next((p for a, p in self.values if a == v), None)
        return v / self.scale

    def from_px4(self, v: float) -> float:
        if self.values:
            return next((a for a, p in self.values if p == v), self.values[0][0])
        return v * self.scale


# The failsafes and limits the sim has, as ArduCopter names and scales them.  Enumerations are
# (ArduPilot value, PX4 value) pairs: the first pair with a value is used each way, so a PX4 setting with no
# ArduPilot twin shows as the nearest one (PX4's "return, then land at critical" as ArduPilot's RTL).
ARDUPILOT_PARAMS: dict[str, ParamAlias] = {
    # FS_GCS_ENABLE 0 off, 1 RTL, 5 land  ->  NAV_DLL_ACT 0 off, 2 return, 3 land
    "FS_GCS_ENABLE": ParamAlias("NAV_DLL_ACT", values=((0, 0), (1, 2), (5, 3))),
    "FS_GCS_TIMEOUT": ParamAlias("COM_DL_LOSS_T"),  # s
    # BATT_FS_LOW_ACT 0 none, 1 land, 2 RTL  ->  COM_LOW_BAT_ACT 0 warn, 2 land, 1 return (3: return, then land)
    "BATT_FS_LOW_ACT": ParamAlias("COM_LOW_BAT_ACT", values=((0, 0), (1, 2), (2, 1), (2, 3))),
    # FENCE_ACTION 0 report, 1 RTL, 2 land, 4 brake  ->  GF_ACTION 1 warn (0 none), 3 return, 5 land, 2 hold
    "FENCE_ACTION": ParamAlias("GF_ACTION", values=((0, 1), (1, 3), (2, 5), (4, 2), (0, 0))),
    "RTL_ALT": ParamAlias("RTL_RETURN_ALT", scale=100.0),  # cm
    "WPNAV_SPEED": ParamAlias("MPC_XY_CRUISE", scale=100.0),  # cm/s
    "LAND_SPEED": ParamAlias("MPC_LAND_SPEED", scale=100.0),  # cm/s
    "PILOT_TKOFF_ALT": ParamAlias("MIS_TAKEOFF_ALT", scale=100.0),  # cm
    "WPNAV_RADIUS": ParamAlias("NAV_ACC_RAD", scale=100.0),  # cm
    "DISARM_DELAY": ParamAlias("COM_DISARM_LAND"),  # s
}

# PX4's words -> ArduCopter's, by prefix (the rest is passed on as it is)
_ARDUPILOT_TEXTS = (
    ("Arming denied: ", "PreArm: "),
    ("Armed by external command", "Arming motors"),
    ("Disarmed", "Disarming motors"),
    ("Landing detected", "Land complete"),
    ("Mission finished, loitering", "Mission complete"),
)


class Flavour:
    """PX4: the wire as PX4 SITL speaks it (see the module docstring for what ArduPilot changes)."""

    name = "px4"
    autopilot = M.MAV_AUTOPILOT_PX4
    version = (1 << 24) | (15 << 16) | (0 << 8) | 255  # AUTOPILOT_VERSION flight_sw_version: PX4 v1.15.0 release
    param_encoding = M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE  # INT32 values travel bytewise in the float
    param_aliases: dict[str, ParamAlias] = {}  # parameters shown under other names (none: PX4's own)
    home_item = False  # mission item 0 is home
    takeoff_needs_guided = False
    auto_waits_for_start = False  # the mission mode, entered on the ground, waits for MAV_CMD_MISSION_START

    def custom_mode(self, mode: FlightMode, guided: bool) -> int:
        main, sub = PX4_MODES[mode]
        return (main << 16) | (sub << 24)

    def requested_mode(self, custom: float, sub: float = 0.0) -> tuple[FlightMode | None, bool]:
        """The mode a DO_SET_MODE / SET_MODE asks for, and whether it is GUIDED; (None, False) if unknown."""
        key = (int(custom), int(sub))
        if key[0] in (2, 3, 6):  # manual-ish main modes have no sub mode
            key = (key[0], 0)
        return MODE_BY_PX4.get(key), False

    def decode_set_mode(self, custom_mode: int) -> tuple[FlightMode | None, bool]:
        """SET_MODE's custom_mode field (PX4: main in bits 16-23, sub in 24-31)."""
        return self.requested_mode((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)

    def takeoff_alt_amsl(self, param7: float, home_alt: float) -> float:
        return param7  # PX4: AMSL (NaN: MIS_TAKEOFF_ALT)

    def text(self, text: str) -> str:
        return text

    def params(self, names: list[str]) -> list[str]:
        """The parameters as this autopilot lists them, from the sim's (PX4-named) ``names``."""
        if not self.param_aliases:
            return names
        return [a for a, alias in self.param_aliases.items() if alias.px4 in names]


class ArduPilotFlavour(Flavour):
    name = "ardupilot"
    autopilot = M.MAV_AUTOPILOT_ARDUPILOTMEGA
    version = (4 << 24) | (5 << 16) | (7 << 8) | 255  # as ArduCopter V4.5.7 (official)
    param_encoding = M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST  # values cast to float
    param_aliases = ARDUPILOT_PARAMS
    home_item = True
    takeoff_needs_guided = True
    auto_waits_for_start = True

    def custom_mode(self, mode: FlightMode, guided: bool) -> int:
        if guided and mode in (FlightMode.HOLD, FlightMode.TAKEOFF, FlightMode.OFFBOARD):
            return COPTER["GUIDED"]
        return _COPTER_OF_MODE[mode]

    def requested_mode(self, custom: float, sub: float = 0.0) -> tuple[FlightMode | None, bool]:
        number = int(custom)
        return _MODE_OF_COPTER.get(number), number == COPTER["GUIDED"]

    def decode_set_mode(self, custom_mode: int) -> tuple[FlightMode | None, bool]:
        return self.requested_mode(custom_mode)

    def takeoff_alt_amsl(self, param7: float, home_alt: float) -> float:
        return home_alt + param7  # ArduCopter: metres above home

    def text(self, text: str) -> str:
        for px4, ours in _ARDUPILOT_TEXTS:
            if text.startswith(px4):
                return ours + text[len(px4) :]
        return text


FLAVOURS = {"px4": Flavour(), "ardupilot": ArduPilotFlavour()}
