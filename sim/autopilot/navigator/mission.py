"""MISSION (AUTO.MISSION): fly the uploaded mission item by item — PX4's mission behaviour, simplified.

NAV_TAKEOFF climbs vertically; NAV_WAYPOINT flies there at the mission speed
(MPC_XY_CRUISE or the last DO_CHANGE_SPEED) facing the direction of travel,
is reached inside its acceptance radius (param2, else NAV_ACC_RAD) and
NAV_MC_ALT_RAD, then holds param1 seconds; NAV_LOITER_TIME holds param1 s at
its position; NAV_DELAY / CONDITION_DELAY hold param1 s where the vehicle
is; NAV_LOITER_UNLIM holds for ever; NAV_LAND flies over its lat/lon (if
given) and lands there; NAV_RETURN_TO_LAUNCH switches to RTL; DO_JUMP
repeats; CONDITION_YAW turns.  Camera / gimbal / ROI items are accepted and
skipped (the sim camera is fixed).  Items without a position run through in
the same tick.  Starting on the ground takes off to MIS_TAKEOFF_ALT (or the
first item's NAV_TAKEOFF height, if higher) first.  When the mission ends
the vehicle says so and holds; MISSION_ITEM_REACHED goes to the outbox for
every item reached (none for NAV_RETURN_TO_LAUNCH, as PX4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

from sim.autopilot.items import (
    CONDITION_DELAY,
    CONDITION_YAW,
    DO_CHANGE_SPEED,
    DO_JUMP,
    MISSION_ITEMS,
    NAV_DELAY,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_UNLIM,
    NAV_RTL,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    SKIPPED_COMMANDS,
    MissionItem,
    item_height,
    item_ned,
)
from sim.autopilot.navigator.land import descend
from sim.autopilot.navigator.navigator_mode import NavigatorMode
from sim.autopilot.status import FlightMode, LandedState, MissionState
from sim.control import Setpoint


class MissionPhase(Enum):
    """Where the current item is: the mission takeoff, flying to it, holding at it, landing at it."""

    TAKEOFF = "takeoff"
    GO = "go"
    HOLD = "hold"
    LAND = "land"


@dataclass
class MissionProgress:
    """Progress through the mission: the current item and how far it is done."""

    seq: int = 0
    phase: MissionPhase = MissionPhase.GO
    hold_until: float = 0.0  # sim time the HOLD phase ends
    target: tuple[float, float, float] | None = None  # local NED of the current item, once started
    jumps: dict[int, int] = field(default_factory=dict)  # DO_JUMP seq -> jumps made


_TAKEOFF, _GO, _HOLD, _LAND = MissionPhase.TAKEOFF, MissionPhase.GO, MissionPhase.HOLD, MissionPhase.LAND
_MISSION, _RTL = FlightMode.MISSION, FlightMode.RTL
_TAKING_OFF = LandedState.TAKEOFF
_NO_MISSION, _COMPLETE, _ACTIVE, _PAUSED, _NOT_STARTED = (
    MissionState.NO_MISSION, MissionState.COMPLETE, MissionState.ACTIVE, MissionState.PAUSED, MissionState.NOT_STARTED,
)  # fmt: skip
_DELAYS = (NAV_DELAY, CONDITION_DELAY)
_HOLDING_ITEMS = (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_DELAY, CONDITION_DELAY)  # param1 is a hold time


class MissionMode(NavigatorMode):
    def __init__(self, nav):
        super().__init__(nav)
        self.progress = MissionProgress()
        self.done = False  # the last item finished (or the vehicle landed in the mission)
        self.last_target: tuple[float, float, float] | None = None  # local NED of the last positional item reached
        self.ended_in_rtl = False  # the mission's last item was NAV_RETURN_TO_LAUNCH
        self._resume_rtl = False

    # --- progress ------------------------------------------------------------------

    def reset(self, seq: int = 0) -> None:
        """Start over at item ``seq`` (a new upload, MISSION_SET_CURRENT, MISSION_START)."""
        self.progress = MissionProgress(seq=seq)
        self.done = False
        self.last_target = None
        self.ended_in_rtl = self._resume_rtl = False

    @property
    def current_seq(self) -> int:
        """The current item as MISSION_CURRENT reports it (the last one once done)."""
        return min(self.progress.seq, max(len(self.nav.missions[MISSION_ITEMS]) - 1, 0))

    @property
    def landing(self) -> bool:
        """Descending at a NAV_LAND item."""
        return self.progress.phase is _LAND

    def state(self) -> MissionState:
        st = self.status
        if not self.nav.missions[MISSION_ITEMS]:
            return _NO_MISSION
        if self.done:
            return _COMPLETE
        if st.mode is _MISSION and st.armed:
            return _ACTIVE
        if self.progress.seq > 0:
            return _PAUSED
        return _NOT_STARTED

    def current(self) -> tuple[int, int, MissionState]:
        """(current item, item count, state), as MISSION_CURRENT reports them."""
        n = len(self.nav.missions[MISSION_ITEMS])
        return min(self.progress.seq, max(n - 1, 0)), n, self.state()

    def finish(self) -> None:
        """The mission is over: say so and hold at its last waypoint (as PX4 does), else where the vehicle is."""
        if not self.done:
            self.done = True
            self.status.say("Mission finished, loitering")
            nav = self.nav
            if self.status.in_air:
                # the last item was reached inside its acceptance radius, metres short of it: hold on the point
                nav.hold_pos = self.last_target if self.last_target is not None else tuple(self.est.p)
            nav.hold_yaw = self.est.yaw()

    def landed(self) -> None:
        """The land detector says the vehicle is down: the mission is over."""
        self.progress.seq = len(self.nav.missions[MISSION_ITEMS])
        self.finish()

    # --- the mode ------------------------------------------------------------------

    def on_activation(self) -> None:
        st = self.status
        if self.done and st.in_air:
            # Resumed after the end (a pause during the final RTL, say): carry on from where the mission stood,
            # never from item 0 in the air: an RTL item goes on returning, otherwise hold at the last waypoint.
            self._resume_rtl = self.ended_in_rtl  # switched to on the first tick (activation must not switch)
            if self.last_target is not None:
                self.nav.hold_pos = self.last_target
            return
        if self.done:
            self.reset()  # on the ground after the end: a new start flies it again, as PX4 does
        if not st.in_air and st.armed:
            # mission takeoff: climb first, then run the items
            nav, ex = self.nav, self.progress
            ex.phase = _TAKEOFF
            alt = self.params["MIS_TAKEOFF_ALT"]
            items = nav.missions[MISSION_ITEMS]
            if items and ex.seq < len(items) and items[ex.seq].command == NAV_TAKEOFF:
                alt = max(alt, item_height(items[ex.seq], st.home.alt))
            p = self.est.p
            ex.target = (p[0], p[1], st.home_ned[2] - alt)
            nav.hold_yaw = self.est.yaw()

    def idles_on_ground(self) -> bool:
        return self.done

    def on_active(self, dt: float) -> Setpoint:
        nav = self.nav
        items = nav.missions[MISSION_ITEMS]
        ex = self.progress
        if self._resume_rtl:
            self._resume_rtl = False
            nav.enter(_RTL)
        if self.done or not items:
            sp = nav.new_setpoint()
            sp.position, sp.yaw = nav.hold_pos, nav.hold_yaw
            return sp
        sp = nav.new_setpoint(nav.mission_speed)
        if ex.phase is _TAKEOFF:
            if ex.target is None:
                self.on_activation()
                if ex.phase is not _TAKEOFF or ex.target is None:
                    return sp
            sp.position, sp.yaw = ex.target, nav.hold_yaw
            self.status.landed_state = _TAKING_OFF
            if abs(self.est.p[2] - ex.target[2]) < 0.5:
                ex.phase = _GO
                ex.target = None
                if items[ex.seq].command == NAV_TAKEOFF:
                    self._item_done()
            return sp
        for _ in range(len(items) + 1):  # run through non-positional items in one tick
            if ex.seq >= len(items):
                self.finish()
                sp.position, sp.yaw = nav.hold_pos, nav.hold_yaw
                return sp
            if not self._item(items[ex.seq], sp):
                return sp
        return sp

    def _item(self, it: MissionItem, sp: Setpoint) -> bool:
        """Fly ``it``; True when it finished this tick and the next one should start."""
        nav, st, ex = self.nav, self.status, self.progress
        p = self.est.p
        P = self.params
        cmd = it.command
        if cmd == DO_CHANGE_SPEED:
            if it.param2 > 0:
                nav.mission_speed = min(it.param2, P["MPC_XY_VEL_MAX"])
            elif it.param2 == -1:
                nav.mission_speed = None
            return self._item_done()
        if cmd == DO_JUMP:
            target, repeat = int(it.param1), int(it.param2)
            done = ex.jumps.get(it.seq, 0)
            if 0 <= target < len(nav.missions[MISSION_ITEMS]) and (repeat < 0 or done < repeat):
                ex.jumps[it.seq] = done + 1
                st.reached.append(it.seq)
                ex.seq, ex.phase, ex.target = target, _GO, None
                return True
            return self._item_done()
        if cmd in SKIPPED_COMMANDS or cmd == CONDITION_YAW:
            if cmd == CONDITION_YAW:
                nav.hold_yaw = math.radians(it.param1)
            return self._item_done()
        if cmd == NAV_RTL:
            self._item_done(reached=False)  # PX4 sends no MISSION_ITEM_REACHED for it (MAVSDK counts on that)
            if ex.seq >= len(nav.missions[MISSION_ITEMS]):
                self.done = self.ended_in_rtl = True
            nav.enter(_RTL)
            return False
        if ex.target is None:
            tgt = item_ned(it, nav.origin, st.home.alt)
            if cmd == NAV_TAKEOFF:
                tgt = (p[0], p[1], st.home_ned[2] - item_height(it, st.home.alt))
            elif cmd in _DELAYS or tgt is None:
                tgt = nav.hold_pos if st.in_air else (p[0], p[1], p[2])
                if cmd == NAV_LAND:
                    tgt = (p[0], p[1], p[2])
            if cmd == NAV_LAND and tgt is not None:
                tgt = (tgt[0], tgt[1], p[2])  # fly over the point at the current height, then descend
            ex.target = tgt
            ex.phase = _GO
        tn, te, td = ex.target
        dist = math.hypot(tn - p[0], te - p[1])
        if ex.phase is _GO:
            sp.position = ex.target
            if dist > 2.0:
                nav.hold_yaw = math.atan2(te - p[1], tn - p[0])
            sp.yaw = nav.hold_yaw if math.isnan(it.param4) or cmd != NAV_WAYPOINT else math.radians(it.param4)
            acc = it.param2 if (cmd == NAV_WAYPOINT and it.param2 > 0) else P["NAV_ACC_RAD"]
            if cmd == NAV_LAND:
                acc = 1.0
            if cmd in _DELAYS:
                acc = math.inf
            if dist <= acc and abs(td - p[2]) <= max(P["NAV_MC_ALT_RAD"], 0.3):
                if cmd == NAV_LAND:
                    nav.hold_pos = (tn, te, p[2])
                    nav.hold_yaw = self.est.yaw()
                    ex.phase = _LAND
                    st.reached.append(it.seq)
                    return False
                hold = it.param1 if cmd in _HOLDING_ITEMS else 0.0
                if cmd == NAV_LOITER_UNLIM:
                    hold = math.inf
                st.reached.append(it.seq)
                nav.hold_pos = self.last_target = ex.target
                if hold > 0:
                    ex.phase = _HOLD
                    ex.hold_until = nav.t + hold
                else:
                    return self._item_done(reached=False)
            return False
        if ex.phase is _HOLD:
            sp.position, sp.yaw = nav.hold_pos, nav.hold_yaw
            if nav.t >= ex.hold_until:
                return self._item_done(reached=False)
            return False
        if ex.phase is _LAND:
            descend(nav, sp)
            return False
        return False

    def _item_done(self, reached: bool = True) -> bool:
        ex = self.progress
        if reached:
            self.status.reached.append(ex.seq)
        ex.seq += 1
        ex.phase, ex.target = _GO, None
        return True
