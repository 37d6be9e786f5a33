"""How the navigator executes mission items (in-process, unpaced): takeoff, holds, DO_JUMP, speed, NAV_LAND, NAV_RTL."""

from __future__ import annotations

import math

import numpy as np

from flights.common.frames import ned_to_geodetic
from sim import SimConfig, Simulator
from sim.autopilot import MissionItem

REL = 6  # MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
MISSION_FRAME = 2


def _item(seq, command, n=0.0, e=0.0, h=0.0, p1=0.0, p2=0.0, frame=REL, home=None):
    if frame == MISSION_FRAME:
        return MissionItem(seq, frame, command, 0, 1, p1, p2, 0.0, math.nan, 0, 0, 0.0)
    lat, lon, _ = ned_to_geodetic(n, e, 0.0, home)
    return MissionItem(
        seq, frame, command, 0, 1, p1, p2, 0.0, math.nan, int(round(lat * 1e7)), int(round(lon * 1e7)), h
    )


def _sim() -> Simulator:
    sim = Simulator(SimConfig(api_port=None, gcs_port=None, params={"RTL_RETURN_ALT": 15.0}))
    sim.run_for(1.0)
    return sim


def test_a_mission_started_on_the_ground_takes_off_flies_jumps_and_lands_at_its_land_item():
    sim = _sim()
    home = sim.cfg.home
    items = [
        _item(0, 22, h=8.0, home=home),  # NAV_TAKEOFF
        _item(1, 16, 15, 0, 8.0, p1=2.0, p2=1.0, home=home),  # WAYPOINT, hold 2 s
        _item(2, 178, p1=1, p2=3.0, frame=MISSION_FRAME),  # DO_CHANGE_SPEED 3 m/s
        _item(3, 16, 15, 15, 8.0, p2=1.0, home=home),
        _item(4, 177, p1=1, p2=1, frame=MISSION_FRAME),  # DO_JUMP to 1, once
        _item(5, 21, 0, 15, 0.0, home=home),  # NAV_LAND at (0, 15)
    ]
    ap = sim.autopilot
    ap.set_mission(0, items)
    assert ap.set_mode("MISSION")[0] and ap.arm()[0]
    visits, speeds = {1: 0, 3: 0}, []
    near = {1: False, 3: False}
    for _ in range(int(150 / 0.1)):
        sim.run_for(0.1)
        tr = sim.truth()
        for seq, target in ((1, (15, 0, -8)), (3, (15, 15, -8))):
            inside = np.linalg.norm(tr.position_ned - target) < 1.2
            if inside and not near[seq]:
                visits[seq] += 1
            near[seq] = inside
        if ap.exec.seq == 3:
            speeds.append(np.linalg.norm(tr.velocity_ned[:2]))
        if not ap.armed and not tr.in_air:
            break
    assert not ap.armed and ap.mission_done
    assert visits == {1: 2, 3: 2}  # the DO_JUMP flew 1..3 a second time
    assert 2.8 < np.median(speeds) and max(speeds) < 3.6  # DO_CHANGE_SPEED to 3 m/s (MPC_XY_CRUISE is 5)
    assert np.linalg.norm(sim.truth().position_ned[:2] - [0, 15]) < 1.5  # landed at the NAV_LAND point


def test_a_mission_ending_in_return_to_launch_comes_home_and_reports_it_done():
    sim = _sim()
    home = sim.cfg.home
    items = [
        _item(0, 16, 20, 0, 6.0, p2=1.0, home=home),
        _item(1, 19, 20, 20, 6.0, p1=3.0, home=home),  # LOITER_TIME 3 s
        _item(2, 20, frame=MISSION_FRAME),  # RETURN_TO_LAUNCH
    ]
    ap = sim.autopilot
    ap.set_mission(0, items)
    assert ap.arm()[0] and ap.set_mode("MISSION")[0]
    reached_at = {}
    for _ in range(int(200 / 0.1)):
        sim.run_for(0.1)
        for seq in ap.reached:
            reached_at.setdefault(seq, sim.time_s)
        if not ap.armed:
            break
    assert not ap.armed and ap.mission_done
    assert set(reached_at) == {0, 1}  # no MISSION_ITEM_REACHED for the RTL item, as PX4
    assert np.linalg.norm(sim.truth().position_ned[:2]) < 1.5


def test_return_to_launch_goes_to_the_nearest_rally_point():
    sim = _sim()
    home = sim.cfg.home
    ap = sim.autopilot
    ap.set_mission(2, [_item(0, 5100, 60, 0, 10.0, home=home), _item(1, 5100, -50, -50, 10.0, home=home)])
    ap.params.set("MIS_TAKEOFF_ALT", 6.0)
    assert ap.arm()[0] and ap.takeoff()[0]
    assert sim.run_until(lambda s: s.autopilot.mode == "HOLD" and s.autopilot.in_air, 20)
    lat, lon, alt = ned_to_geodetic(45.0, 0.0, -6.0, home)
    assert ap.reposition(float(lat), float(lon), float(alt), 8.0, math.nan)[0]
    assert sim.run_until(lambda s: np.linalg.norm(s.truth().position_ned[:2] - [45, 0]) < 1.0, 30)
    assert ap.rtl()[0]
    assert sim.run_until(lambda s: not s.autopilot.armed, 120)
    assert np.linalg.norm(sim.truth().position_ned[:2] - [60, 0]) < 1.5  # the rally point 15 m away, not home
