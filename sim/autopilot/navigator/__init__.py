"""The navigator and its modes, one module each, as PX4's src/modules/navigator."""

from sim.autopilot.navigator.hold import AltitudeHoldMode, HoldMode
from sim.autopilot.navigator.land import LandMode, descend
from sim.autopilot.navigator.mission import MissionMode, MissionPhase, MissionProgress
from sim.autopilot.navigator.navigator import Navigator
from sim.autopilot.navigator.navigator_mode import NavigatorMode
from sim.autopilot.navigator.offboard import OffboardMode, OffboardSetpoint
from sim.autopilot.navigator.rtl import RtlMode, RtlPhase
from sim.autopilot.navigator.takeoff import TakeoffMode

__all__ = [
    "AltitudeHoldMode",
    "HoldMode",
    "LandMode",
    "MissionMode",
    "MissionPhase",
    "MissionProgress",
    "Navigator",
    "NavigatorMode",
    "OffboardMode",
    "OffboardSetpoint",
    "RtlMode",
    "RtlPhase",
    "TakeoffMode",
    "descend",
]
