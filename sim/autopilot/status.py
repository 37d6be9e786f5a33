"""What the autopilot publishes: :class:`VehicleStatus` and the enums its fields take.

Like PX4's ``vehicle_status`` / ``vehicle_land_detected`` topics, this is the
one object the rest of the sim reads (the simulator's loop, the MAVLink
endpoint): armed, flight mode, landed state, motors, home, the setpoint for
the position controller, the failsafe flags, and an outbox of STATUSTEXTs and
MISSION_ITEM_REACHED sequence numbers that the endpoint drains.  The commander,
the navigator and the land detector write it; nobody else should.

Enum values are the MAVLink / PX4 numbers, so they go on the wire as they are.
``FlightMode`` is a ``str`` enum whose values are the names callers have
always used ("HOLD", "MISSION", ...), so ``status.mode == "HOLD"`` holds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum, IntEnum

from flights.common.frames import GeoPoint
from sim.control import Setpoint


class FlightMode(str, Enum):
    """The modes the sim flies.  POSCTL holds position (there are no sticks); ALTCTL keeps the last hold point."""

    POSCTL = "POSCTL"
    ALTCTL = "ALTCTL"
    OFFBOARD = "OFFBOARD"
    TAKEOFF = "TAKEOFF"
    HOLD = "HOLD"
    MISSION = "MISSION"
    RTL = "RTL"
    LAND = "LAND"

    def __str__(self) -> str:
        return self.value


# PX4 custom modes, custom_mode = (main << 16) | (sub << 24): mode -> (main, sub)
PX4_MODES: dict[FlightMode, tuple[int, int]] = {
    FlightMode.POSCTL: (3, 0),
    FlightMode.ALTCTL: (2, 0),
    FlightMode.OFFBOARD: (6, 0),
    FlightMode.TAKEOFF: (4, 2),
    FlightMode.HOLD: (4, 3),
    FlightMode.MISSION: (4, 4),
    FlightMode.RTL: (4, 5),
    FlightMode.LAND: (4, 6),
}
MODE_BY_PX4: dict[tuple[int, int], FlightMode] = {v: k for k, v in PX4_MODES.items()}


class LandedState(IntEnum):
    """MAV_LANDED_STATE, as EXTENDED_SYS_STATE reports it."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class Motors(str, Enum):
    """What the rotors do: stopped (disarmed), idling on the ground (armed), or flying the setpoint."""

    OFF = "off"
    IDLE = "idle"
    FLY = "fly"

    def __str__(self) -> str:
        return self.value


class BatteryWarning(IntEnum):
    """Which battery threshold has been crossed since arming (each failsafe fires once)."""

    NONE = 0
    LOW = 1
    CRITICAL = 2


class MissionState(IntEnum):
    """MISSION_STATE, as MISSION_CURRENT reports it."""

    NO_MISSION = 1
    NOT_STARTED = 2
    ACTIVE = 3
    PAUSED = 4
    COMPLETE = 5


class Severity(IntEnum):
    """MAV_SEVERITY of a STATUSTEXT."""

    CRITICAL = 2
    WARNING = 4
    INFO = 6


_INFO = Severity.INFO


@dataclass(slots=True, eq=False)
class VehicleStatus:
    """The autopilot's published state (see the module docstring for who writes and who reads it)."""

    home: GeoPoint  # set again at arming
    armed: bool = False
    mode: FlightMode = FlightMode.HOLD
    in_air: bool = False
    landed_state: LandedState = LandedState.ON_GROUND
    motors: Motors = Motors.OFF
    home_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    home_changed: bool = True  # HOME_POSITION is due (see take_home_changed)
    setpoint: Setpoint = field(default_factory=Setpoint)  # what the position controller flies
    gcs_lost: bool = False  # the endpoint's verdict on GCS heartbeats, relayed by the simulator
    gps_valid: bool = False  # the estimator has a GPS position (HEARTBEAT's system_status is CRITICAL without)
    failed_motors: set[int] = field(default_factory=set)
    battery_level: BatteryWarning = BatteryWarning.NONE
    fence_breached: bool = False
    statustext: list[tuple[int, str]] = field(default_factory=list)  # outbox: (MAV_SEVERITY, text)
    reached: list[int] = field(default_factory=list)  # outbox: MISSION_ITEM_REACHED seqs

    def say(self, text: str, severity: int = _INFO) -> None:
        """Queue a STATUSTEXT (at most 50 characters, as MAVLink carries)."""
        self.statustext.append((severity, text[:50]))

    def take_home_changed(self) -> bool:
        """True once after home moved (arming, DO_SET_HOME): the endpoint sends HOME_POSITION then."""
        changed = self.home_changed
        self.home_changed = False
        return changed
