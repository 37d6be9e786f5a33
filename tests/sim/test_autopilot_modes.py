"""The navigator's modes one by one, on a fake vehicle state (no JSBSim): hold, takeoff, land, rtl, offboard, mission."""

from __future__ import annotations

import math

import pytest

from sim.autopilot import FlightMode, LandedState, MissionState, Motors
from sim.autopilot.navigator import MissionPhase, RtlPhase
from sim.control import Setpoint
from tests.sim.autopilot_fakes import HOME, MISSION_FRAME, PointMass, geo, item, navigator

HOLD, ALTCTL, TAKEOFF, MISSION, RTL, LAND, OFFBOARD = (
    FlightMode.HOLD, FlightMode.ALTCTL, FlightMode.TAKEOFF, FlightMode.MISSION, FlightMode.RTL, FlightMode.LAND,
    FlightMode.OFFBOARD,
)  # fmt: skip
WAYPOINT, LOITER_UNLIM, RETURN, NAV_LAND, NAV_TAKEOFF, DO_JUMP, CHANGE_SPEED, CONDITION_YAW = (
    16,
    17,
    20,
    21,
    22,
    177,
    178,
    115,
)


def texts(st) -> list[str]:
    return [t for _, t in st.statustext]


# --- hold -------------------------------------------------------------------------


def test_hold_in_the_air_holds_where_it_is_entered_facing_the_same_way():
    nav, st, est = navigator(p=(3.0, 4.0, -10.0), yaw=0.5)
    nav.enter(HOLD)  # HOLD again: it captures the position anew
    est.p = [6.0, 6.0, -12.0]
    sp = nav.active.on_active(0.02)
    assert sp.position == (3.0, 4.0, -10.0) and sp.yaw == 0.5
    assert sp.speed_xy == 5.0  # MPC_XY_CRUISE


def test_hold_on_the_ground_keeps_its_point_and_idles_the_motors():
    nav, st, est = navigator(in_air=False)
    nav.hold_pos = (1.0, 2.0, -5.0)
    nav.enter(HOLD)
    assert nav.hold_pos == (1.0, 2.0, -5.0)
    st.motors = Motors.IDLE
    nav.update(0.02)
    assert st.motors is Motors.IDLE and st.setpoint.position is None  # nothing to fly


def test_a_reposition_moves_the_hold_point_with_its_own_speed_until_hold_is_entered_again():
    nav, st, est = navigator(p=(0.0, 0.0, -10.0))
    nav.enter(HOLD)
    nav.mission_speed = 3.0
    lat, lon, alt = geo(20.0, -5.0, 12.0)
    nav.hold.reposition(lat, lon, alt, 8.0, 90.0)
    sp = nav.hold.on_active(0.02)
    assert sp.position == pytest.approx((20.0, -5.0, -12.0), abs=1e-3)
    assert sp.yaw == pytest.approx(math.pi / 2) and sp.speed_xy == 8.0
    nav.hold.reposition(math.nan, math.nan, math.nan, 0.0, math.nan)  # NaN keeps each field; no speed of its own
    sp = nav.hold.on_active(0.02)
    assert sp.position == pytest.approx((20.0, -5.0, -12.0), abs=1e-3) and sp.speed_xy == 3.0  # the mission speed
    nav.hold.reposition(lat, lon, alt, 8.0, math.nan)
    nav.enter(HOLD)
    assert nav.hold.on_active(0.02).speed_xy == 3.0  # a reposition's speed is for that reposition only


def test_altctl_flies_the_last_hold_point_without_capturing_a_new_one():
    nav, st, est = navigator(p=(0.0, 0.0, -10.0))
    nav.enter(HOLD)
    est.p = [15.0, 0.0, -20.0]
    nav.enter(ALTCTL)
    assert st.mode is ALTCTL and nav.active.on_active(0.02).position == (0.0, 0.0, -10.0)


# --- takeoff ----------------------------------------------------------------------


def test_takeoff_climbs_where_it_stands_then_holds_the_takeoff_point():
    nav, st, est = navigator(p=(2.0, 3.0, 0.0), yaw=1.0, in_air=False)
    nav.takeoff.target_d = -8.0
    nav.activate(TAKEOFF)
    nav.update(0.02)
    assert st.motors is Motors.FLY and st.landed_state is LandedState.TAKEOFF
    assert st.setpoint.position == (2.0, 3.0, -8.0) and st.setpoint.yaw == 1.0
    est.p, est.heading = [2.2, 3.1, -7.8], 0.2
    nav.update(0.02)
    assert st.mode is HOLD and "Takeoff complete" in texts(st)
    nav.update(0.02)
    assert st.setpoint.position == (2.0, 3.0, -8.0) and st.setpoint.yaw == 1.0  # the takeoff point, not a capture


# --- land -------------------------------------------------------------------------


@pytest.mark.parametrize("height, vz", [(20.0, 1.5), (7.5, 1.1), (3.0, 0.7)])
def test_land_descends_fast_up_high_and_slowly_near_the_ground(height, vz):
    nav, st, est = navigator(p=(5.0, 6.0, -height), yaw=0.3)
    nav.enter(LAND)
    est.p = [7.0, 6.0, -height]  # drifted: the captured point stays
    sp = nav.active.on_active(0.02)
    assert sp.position[:2] == (5.0, 6.0) and math.isnan(sp.position[2])
    assert sp.velocity == pytest.approx((0.0, 0.0, vz)) and sp.yaw == 0.3
    assert st.landed_state is LandedState.LANDING


def test_land_without_gps_holds_zero_velocity_and_descends():
    nav, st, est = navigator(p=(5.0, 6.0, -3.0))
    est.gps_ok = False
    nav.enter(LAND)
    sp = nav.active.on_active(0.02)
    assert sp.position is None and sp.velocity == (0.0, 0.0, 0.7)


def test_entering_the_mode_it_is_in_does_nothing_but_for_hold():
    nav, st, est = navigator(p=(5.0, 6.0, -3.0))
    nav.enter(LAND, "going down")
    est.p = [9.0, 9.0, -3.0]
    nav.enter(LAND, "again")
    assert nav.hold_pos == (5.0, 6.0, -3.0) and texts(st) == ["going down"]


# --- rtl --------------------------------------------------------------------------


def test_rtl_climbs_returns_descends_waits_and_lands():
    params = {"RTL_RETURN_ALT": 15.0, "RTL_DESCEND_ALT": 5.0, "RTL_LAND_DELAY": 2.0}
    nav, st, est = navigator(params, p=(40.0, 0.0, -6.0))
    nav.enter(RTL)
    rtl = nav.rtl
    assert rtl.phase is RtlPhase.CLIMB and rtl.destination == (0.0, 0.0)
    assert rtl.on_active(0.02).position == (40.0, 0.0, -15.0)
    est.p = [40.0, 0.0, -14.5]
    rtl.on_active(0.02)
    assert rtl.phase is RtlPhase.RETURN and "RTL: climbed, returning" in texts(st)
    sp = rtl.on_active(0.02)
    assert sp.position == (0.0, 0.0, -15.0) and sp.yaw == pytest.approx(math.pi)  # facing home
    est.p = [0.5, 0.0, -15.0]
    rtl.on_active(0.02)
    assert rtl.phase is RtlPhase.DESCEND
    assert rtl.on_active(0.02).position == (0.0, 0.0, -5.0)  # down to RTL_DESCEND_ALT
    est.p = [0.2, 0.0, -5.3]
    nav.t = 10.0
    assert rtl.on_active(0.02).position == (0.0, 0.0, -5.3) and rtl.phase is RtlPhase.DELAY
    nav.t = 12.1
    sp = rtl.on_active(0.02)
    assert rtl.phase is RtlPhase.LAND and sp.velocity == pytest.approx((0.0, 0.0, 0.748))  # 5.3 m: still blending
    assert sp.position[:2] == (0.0, 0.0) and st.landed_state is LandedState.LANDING


def test_rtl_goes_to_the_nearest_rally_point_and_skips_the_climb_when_close():
    nav, st, est = navigator({"RTL_DESCEND_ALT": 5.0}, p=(57.0, 0.0, -10.0))
    nav.missions[2] = [
        item(0, 5100, 60.0, 0.0, 10.0, mission_type=2),
        item(1, 5100, -50.0, -50.0, 10.0, mission_type=2),
    ]
    nav.enter(RTL)
    assert nav.rtl.destination == pytest.approx((60.0, 0.0), abs=0.01)
    sp = nav.rtl.on_active(0.02)
    assert nav.rtl.phase is RtlPhase.DESCEND and sp.position[2] == -5.0  # 3 m away: no climb


# --- offboard ---------------------------------------------------------------------


def test_offboard_flies_the_streamed_position_or_velocity():
    nav, st, est = navigator(p=(0.0, 0.0, -5.0), yaw=0.4)
    nav.offboard.receive((1.0, 2.0, -6.0), None, math.nan)
    nav.enter(OFFBOARD)
    sp = nav.active.on_active(0.02)
    assert sp.position == (1.0, 2.0, -6.0) and sp.yaw == 0.4 and sp.speed_xy == 12.0  # MPC_XY_VEL_MAX
    nav.offboard.receive(None, (1.0, 0.0, 0.0), 1.5)
    sp = nav.active.on_active(0.02)
    assert sp.position is None and sp.velocity == (1.0, 0.0, 0.0) and sp.yaw == 1.5


def test_offboard_setpoints_older_than_a_second_hold_where_it_is():
    nav, st, est = navigator(p=(0.0, 0.0, -5.0))
    nav.offboard.receive((1.0, 2.0, -6.0), None, math.nan)
    nav.enter(OFFBOARD)
    est.p = [3.0, 3.0, -5.0]
    nav.wall = 1.01
    assert not nav.offboard.streaming()
    sp = nav.active.on_active(0.02)
    assert st.mode is HOLD and "Offboard setpoints lost: holding" in texts(st)
    assert sp.position == (3.0, 3.0, -5.0)


# --- mission ----------------------------------------------------------------------


def test_a_mission_started_on_the_ground_takes_off_first():
    nav, st, est = navigator(p=(1.0, 1.0, 0.0), in_air=False)
    nav.missions[0] = [item(0, NAV_TAKEOFF, h=8.0), item(1, WAYPOINT, 20.0, 0.0, 8.0)]
    nav.activate(MISSION)
    m = nav.mission
    assert m.progress.phase is MissionPhase.TAKEOFF and m.progress.target == (1.0, 1.0, -8.0)  # NAV_TAKEOFF > 2.5 m
    nav.update(0.02)
    assert st.setpoint.position == (1.0, 1.0, -8.0) and st.landed_state is LandedState.TAKEOFF
    est.p = [1.0, 1.0, -7.6]
    nav.update(0.02)
    assert m.progress.seq == 1 and st.reached == [0]  # the NAV_TAKEOFF item is reached by the climb


def test_a_waypoint_is_reached_then_held_then_the_next_one_starts():
    nav, st, est = navigator(p=(0.0, 0.0, -8.0))
    nav.missions[0] = [item(0, WAYPOINT, 10.0, 0.0, 8.0, p1=2.0), item(1, WAYPOINT, 20.0, 0.0, 8.0)]
    nav.activate(MISSION)
    m = nav.mission
    sp = m.on_active(0.02)
    assert sp.position == pytest.approx((10.0, 0.0, -8.0), abs=0.02) and sp.yaw == pytest.approx(0.0, abs=0.01)
    est.p = [9.0, 0.0, -8.2]  # inside NAV_ACC_RAD (2 m) and NAV_MC_ALT_RAD
    nav.t = 5.0
    m.on_active(0.02)
    assert st.reached == [0] and m.progress.phase is MissionPhase.HOLD and m.progress.hold_until == 7.0
    nav.t = 7.0
    sp = m.on_active(0.02)
    assert m.progress.seq == 1 and st.reached == [0]
    assert sp.position == pytest.approx((20.0, 0.0, -8.0), abs=0.02)


def test_items_without_a_position_run_through_in_one_tick():
    nav, st, est = navigator(p=(0.0, 0.0, -8.0))
    nav.missions[0] = [
        item(0, CHANGE_SPEED, p1=1, p2=3.0, frame=MISSION_FRAME),
        item(1, CONDITION_YAW, p1=90.0, frame=MISSION_FRAME),
        item(2, 201, frame=MISSION_FRAME),  # DO_MOUNT_CONTROL: accepted, skipped
        item(3, WAYPOINT, 1.5, 0.0, 8.0, p2=1.0),  # 1.5 m away: not reached, too close to turn towards
    ]
    nav.activate(MISSION)
    sp = nav.mission.on_active(0.02)
    assert st.reached == [0, 1, 2] and nav.mission.progress.seq == 3
    assert nav.mission_speed == 3.0 and sp.yaw == pytest.approx(math.pi / 2)  # CONDITION_YAW's heading
    assert nav.mission.on_active(0.02).speed_xy == 3.0


def test_the_end_of_a_mission_says_so_and_holds():
    nav, st, est = navigator(p=(0.0, 0.0, -8.0))
    nav.missions[0] = [item(0, WAYPOINT, 1.0, 0.0, 8.0)]
    nav.activate(MISSION)
    m = nav.mission
    assert m.state() is MissionState.ACTIVE
    m.on_active(0.02)
    assert m.done and "Mission finished, loitering" in texts(st) and m.state() is MissionState.COMPLETE
    assert m.current() == (0, 1, MissionState.COMPLETE)
    est.p = [4.0, 0.0, -8.0]
    # it holds on the last waypoint itself (as PX4 does), not where it was when it came inside NAV_ACC_RAD
    assert m.on_active(0.02).position == pytest.approx((1.0, 0.0, -8.0), abs=0.02)


def test_a_mission_resumed_after_its_end_in_the_air_holds_at_its_last_waypoint_not_item_0():
    nav, st, est = navigator(p=(0.0, 0.0, -8.0))
    nav.missions[0] = [item(0, WAYPOINT, 30.0, 0.0, 8.0), item(1, WAYPOINT, 40.0, 0.0, 8.0)]
    nav.activate(MISSION)
    m = nav.mission
    m.progress.seq = 1
    est.p = [39.0, 0.0, -8.0]
    m.on_active(0.02)
    m.on_active(0.02)
    assert m.done
    nav.enter(HOLD)
    est.p = [45.0, 3.0, -8.0]  # paused, drifted
    nav.activate(MISSION)  # `mission resume`
    sp = m.on_active(0.02)
    assert m.done and st.mode is MISSION and sp.position == pytest.approx((40.0, 0.0, -8.0), abs=0.02)


def test_a_pause_during_the_final_rtl_item_resumes_the_return_not_the_mission():
    nav, st, est = navigator({"RTL_RETURN_ALT": 15.0}, p=(0.0, 0.0, -8.0))
    nav.missions[0] = [item(0, WAYPOINT, 0.5, 0.0, 8.0), item(1, RETURN, frame=MISSION_FRAME)]
    nav.activate(MISSION)
    nav.mission.on_active(0.02)
    assert st.mode is RTL and nav.mission.done
    nav.rtl.on_active(0.02)
    est.p = [60.0, 0.0, -15.0]  # out on the way home when paused
    nav.enter(HOLD)
    st.reached.clear()
    nav.activate(MISSION)  # `mission resume`
    nav.update(0.02)
    assert st.mode is RTL and st.reached == []  # returning again, no item flown twice
    assert nav.mission.progress.seq == 2


def test_a_mission_started_again_after_landing_flies_from_item_0():
    nav, st, est = navigator(p=(0.0, 0.0, -8.0))
    nav.missions[0] = [item(0, WAYPOINT, 1.0, 0.0, 8.0)]
    nav.activate(MISSION)
    nav.mission.on_active(0.02)
    assert nav.mission.done
    st.in_air = False
    nav.activate(MISSION)
    assert not nav.mission.done and nav.mission.progress.seq == 0


def test_mission_state_follows_upload_start_and_pause():
    nav, st, est = navigator(p=(0.0, 0.0, -8.0))
    assert nav.mission.state() is MissionState.NO_MISSION
    nav.missions[0] = [item(0, WAYPOINT, 0.5, 0.0, 8.0), item(1, WAYPOINT, 30.0, 0.0, 8.0)]
    assert nav.mission.state() is MissionState.NOT_STARTED
    nav.activate(MISSION)
    nav.mission.on_active(0.02)
    assert nav.mission.state() is MissionState.ACTIVE and nav.mission.current() == (1, 2, MissionState.ACTIVE)
    nav.enter(HOLD)
    assert nav.mission.state() is MissionState.PAUSED


def test_nav_return_to_launch_switches_to_rtl_without_a_reached_message():
    nav, st, est = navigator({"RTL_RETURN_ALT": 15.0}, p=(0.0, 0.0, -8.0))
    nav.missions[0] = [item(0, RETURN, frame=MISSION_FRAME)]
    nav.activate(MISSION)
    nav.mission.on_active(0.02)
    assert st.mode is RTL and st.reached == [] and nav.mission.done


def test_a_mission_jumps_lands_at_its_land_item_and_disarms():
    """The whole loop on a point mass: takeoff, a DO_JUMP flown twice, NAV_LAND at its own point, auto-disarm."""
    pm = PointMass({"MIS_TAKEOFF_ALT": 6.0})
    ap = pm.ap
    ap.set_mission(
        0,
        [
            item(0, WAYPOINT, 8.0, 0.0, 6.0, p2=1.0),
            item(1, WAYPOINT, 8.0, 8.0, 6.0, p2=1.0),
            item(2, DO_JUMP, p1=0, p2=1, frame=MISSION_FRAME),
            item(3, NAV_LAND, 0.0, 8.0, 0.0),
        ],
    )
    assert ap.set_mode("MISSION")[0] and ap.arm()[0]
    reached = []
    while pm.t < 120 and ap.armed:
        pm.step()
        reached += pm.status.reached
        pm.status.reached.clear()
    assert not ap.armed and ap.mission_done and "Landing detected" in texts(pm.status)
    assert reached == [0, 1, 2, 0, 1, 2, 3]  # a DO_JUMP is reached when it jumps and when it is done
    assert math.hypot(pm.est.p[0], pm.est.p[1] - 8.0) < 0.5 and pm.est.p[2] == 0.0


def test_armed_on_the_ground_in_hold_the_motors_idle_and_the_setpoint_stays():
    pm = PointMass()
    assert pm.ap.arm()[0]
    pm.step(1.0)
    assert pm.status.motors is Motors.IDLE and not pm.status.in_air and pm.status.setpoint == Setpoint()
    home = pm.ap.home
    assert (home.lat, home.lon, home.alt) == pytest.approx((HOME.lat, HOME.lon, HOME.alt))  # armed at home
