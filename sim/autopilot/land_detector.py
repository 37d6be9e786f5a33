"""The land detector: decides in air / landed from the estimate and the collective thrust, and when to auto-disarm.

As PX4's multicopter land detector, simplified: the vehicle is in air once
the motors fly and it is 0.5 m up or climbing faster than 0.4 m/s; it has
landed after 1 s of descending (a landing mode, or a mission's NAV_LAND) with
the thrust below 80 % of hover and the vertical speed under 0.25 m/s; it
disarms COM_DISARM_LAND s after landing (never when that is negative).  It
writes ``in_air`` and ``landed_state`` of the :class:`VehicleStatus`; what
follows a landing or a due disarm is the autopilot's to do.
"""

from __future__ import annotations

from enum import Enum

from sim.autopilot.status import LandedState, Motors, VehicleStatus


class LandEvent(Enum):
    LANDED = "landed"
    DISARM = "disarm"  # landed for COM_DISARM_LAND s


# Module-level aliases: an enum member read through its class costs ~0.1 us in the 50 Hz loop.
_FLY = Motors.FLY
_ON_GROUND, _IN_AIR, _TAKEOFF, _LANDING = (
    LandedState.ON_GROUND,
    LandedState.IN_AIR,
    LandedState.TAKEOFF,
    LandedState.LANDING,
)
_TAKEOFF_OR_LANDING = frozenset({_TAKEOFF, _LANDING})
_LANDED, _DISARM = LandEvent.LANDED, LandEvent.DISARM


class LandDetector:
    def __init__(self, params):
        self.params = params
        self.land_since: float | None = None  # when the landed conditions started to hold
        self.landed_at: float | None = None  # when it last landed (for the auto-disarm)

    def reset(self) -> None:
        """Forget the last landing (at arming)."""
        self.land_since = self.landed_at = None

    def update(
        self, st: VehicleStatus, t: float, height: float, vz: float, thrust_ratio: float, mission_landing: bool
    ) -> LandEvent | None:
        """One 50 Hz step at sim time ``t``: ``height`` above home, ``vz`` down, thrust / hover thrust."""
        if not st.in_air:
            if st.motors is _FLY and (height > 0.5 or vz < -0.4):
                st.in_air = True
                st.landed_state = _IN_AIR if st.landed_state != _TAKEOFF else _TAKEOFF
                self.landed_at = None
            elif self.landed_at is not None and self.params["COM_DISARM_LAND"] >= 0:
                if t - self.landed_at > self.params["COM_DISARM_LAND"]:
                    return _DISARM
            return None
        if st.landed_state not in _TAKEOFF_OR_LANDING:
            st.landed_state = _IN_AIR
        descending = st.landed_state == _LANDING or mission_landing
        if descending and thrust_ratio < 0.8 and abs(vz) < 0.25:
            if self.land_since is None:
                self.land_since = t
            elif t - self.land_since > 1.0:
                st.in_air = False
                st.landed_state = _ON_GROUND
                self.landed_at = t
                self.land_since = None
                return _LANDED
        else:
            self.land_since = None
        return None
