"""A fake vehicle for the autopilot's unit tests: a hand-set estimate, a battery, and a point mass that flies the setpoint.

No JSBSim, no controller: :class:`FakeEstimate` is whatever the test says,
and :class:`PointMass` moves it towards the autopilot's setpoint at the
setpoint's speed limits, standing on the ground at home's height.
"""

from __future__ import annotations

import math

from flights.common.frames import GeoPoint, ned_to_geodetic
from sim.autopilot import Autopilot, MissionItem, VehicleStatus
from sim.autopilot.navigator import Navigator
from sim.params import Params

HOME = GeoPoint(47.397742, 8.545594, 488.0)
REL = 6  # MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
MISSION_FRAME = 2
DT = 0.02  # the autopilot's 50 Hz


class FakeEstimate:
    """The estimator's interface the autopilot reads: p, v (NED), yaw(), initialised, gps_valid."""

    def __init__(self, p=(0.0, 0.0, 0.0), yaw: float = 0.0):
        self.p = [float(c) for c in p]
        self.v = [0.0, 0.0, 0.0]
        self.heading = yaw
        self.initialised = True
        self.gps_ok = True

    @property
    def gps_valid(self) -> bool:
        return self.gps_ok

    def yaw(self) -> float:
        return self.heading


class FakeBattery:
    def __init__(self, remaining: float = 1.0):
        self.remaining = remaining


def navigator(params: dict | None = None, p=(0.0, 0.0, 0.0), yaw: float = 0.0, in_air: bool = True):
    """A navigator on its own, armed, at ``p``: (navigator, status, estimate)."""
    st = VehicleStatus(home=HOME, armed=True, in_air=in_air)
    est = FakeEstimate(p, yaw)
    nav = Navigator(st, Params(params), HOME, est, {0: [], 1: [], 2: []})
    return nav, st, est


def item(seq, command, n=0.0, e=0.0, h=0.0, p1=0.0, p2=0.0, p4=math.nan, frame=REL, mission_type=0) -> MissionItem:
    """A MISSION_ITEM_INT at (north, east) from home, ``h`` m above it (frame MISSION: no position)."""
    if frame == MISSION_FRAME:
        return MissionItem(seq, frame, command, 0, 1, p1, p2, 0.0, p4, 0, 0, 0.0, mission_type)
    lat, lon, _ = ned_to_geodetic(n, e, 0.0, HOME)
    return MissionItem(
        seq, frame, command, 0, 1, p1, p2, 0.0, p4, int(round(lat * 1e7)), int(round(lon * 1e7)), h, mission_type
    )


def geo(n: float, e: float, h: float) -> tuple[float, float, float]:
    """(lat, lon, alt AMSL) of a point (north, east) from home, ``h`` m above it."""
    lat, lon, alt = ned_to_geodetic(n, e, -h, HOME)
    return float(lat), float(lon), float(alt)


class PointMass:
    """An :class:`Autopilot` flying a point mass at 50 Hz (``ap``, ``est``, ``battery``, ``t``)."""

    def __init__(self, params: dict | None = None, p=(0.0, 0.0, 0.0)):
        self.est = FakeEstimate(p)
        self.battery = FakeBattery()
        self.ap = Autopilot(Params(params), HOME, self.est, self.battery)
        self.status = self.ap.status
        self.t = 0.0

    def step(self, seconds: float = DT) -> None:
        for _ in range(max(1, round(seconds / DT))):
            self.ap.thrust_ratio = self._move()
            self.t += DT
            self.ap.update(self.t, self.t, DT)

    def run_until(self, condition, timeout_s: float) -> bool:
        end = self.t + timeout_s
        while self.t < end:
            self.step()
            if condition():
                return True
        return False

    def hover(self, height: float = 10.0) -> None:
        """Armed, taken off and holding ``height`` m above home."""
        assert self.ap.arm()[0] and self.ap.takeoff(HOME.alt + height)[0]
        assert self.run_until(lambda: self.ap.mode == "HOLD" and self.status.in_air, 30)
        self.step(2.0)

    def _move(self) -> float:
        """Fly the setpoint for one tick; the thrust ratio the land detector sees."""
        est, sp = self.est, self.status.setpoint
        if str(self.status.motors) != "fly":
            est.v = [0.0, 0.0, 0.0]
            return 0.0
        want = list(sp.velocity)
        for i in range(3):
            if sp.position is not None and not math.isnan(sp.position[i]):
                want[i] += 1.5 * (sp.position[i] - est.p[i])
        h = math.hypot(want[0], want[1])
        if h > sp.speed_xy:
            want[0], want[1] = want[0] * sp.speed_xy / h, want[1] * sp.speed_xy / h
        want[2] = min(max(want[2], -sp.speed_up), sp.speed_down)
        for i in range(3):
            est.v[i] += 0.5 * (want[i] - est.v[i])
            est.p[i] += est.v[i] * DT
        if not math.isnan(sp.yaw):
            est.heading += 0.3 * math.remainder(sp.yaw - est.heading, 2 * math.pi)
        if est.p[2] >= 0.0:  # standing on the ground: thrust below hover while it pushes down
            est.p[2] = 0.0
            est.v[2] = min(est.v[2], 0.0)
            return 0.5 if want[2] >= 0 else 1.0
        return 1.0
