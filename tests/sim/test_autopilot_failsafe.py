"""The failsafe table, and the commander, geofence and land detector that act on it, on a fake vehicle (no JSBSim)."""

from __future__ import annotations

import pytest

from sim.autopilot import BatteryWarning, FlightMode, LandedState, Motors, VehicleStatus
from sim.autopilot.failsafe import (
    PARAM,
    TABLE,
    Failsafe,
    GeofenceAction,
    LinkLossAction,
    LowBatteryAction,
    MotorFailureAction,
    reaction,
)
from sim.autopilot.geofence import Geofence
from sim.autopilot.land_detector import LandDetector, LandEvent
from sim.params import DEFS, Params
from tests.sim.autopilot_fakes import HOME, PointMass, geo, item

HOLD, RTL, LAND, MISSION, OFFBOARD = (
    FlightMode.HOLD,
    FlightMode.RTL,
    FlightMode.LAND,
    FlightMode.MISSION,
    FlightMode.OFFBOARD,
)


def texts(st) -> list[str]:
    return [t for _, t in st.statustext]


# --- the table ----------------------------------------------------------------------

ROWS = [
    # failsafe, action, mode now, GPS, -> mode or None, text
    (Failsafe.GPS_LOSS, 0, MISSION, False, LAND, "GPS lost: descending to land"),
    (Failsafe.LINK_LOSS, LinkLossAction.DISABLED, MISSION, True, None, ""),
    (Failsafe.LINK_LOSS, LinkLossAction.HOLD, MISSION, True, HOLD, "Failsafe: holding"),
    (Failsafe.LINK_LOSS, LinkLossAction.RETURN, MISSION, True, RTL, "Failsafe: returning to launch"),
    (Failsafe.LINK_LOSS, LinkLossAction.RETURN, MISSION, False, LAND, "Failsafe: landing"),  # no GPS: land instead
    (Failsafe.LINK_LOSS, LinkLossAction.LAND, MISSION, True, LAND, "Failsafe: landing"),
    (Failsafe.LINK_LOSS, 5, MISSION, True, None, ""),  # PX4's terminate: not simulated
    (Failsafe.BATTERY_LOW, LowBatteryAction.WARN, MISSION, True, None, ""),
    (Failsafe.BATTERY_LOW, LowBatteryAction.RETURN, MISSION, True, RTL, "Failsafe: returning (battery)"),
    (Failsafe.BATTERY_LOW, LowBatteryAction.RETURN, MISSION, False, None, ""),  # no GPS: nothing to return with
    (Failsafe.BATTERY_LOW, LowBatteryAction.RETURN, LAND, True, None, ""),  # landing already
    (Failsafe.BATTERY_LOW, LowBatteryAction.LAND, MISSION, True, LAND, "Failsafe: landing (battery)"),
    (Failsafe.BATTERY_LOW, LowBatteryAction.RETURN_THEN_LAND, HOLD, True, RTL, "Failsafe: returning (battery)"),
    (Failsafe.BATTERY_CRITICAL, LowBatteryAction.WARN, MISSION, True, None, ""),
    (Failsafe.BATTERY_CRITICAL, LowBatteryAction.RETURN, MISSION, False, RTL, "Failsafe: returning (battery)"),
    (Failsafe.BATTERY_CRITICAL, LowBatteryAction.RETURN, LAND, True, None, ""),
    (Failsafe.BATTERY_CRITICAL, LowBatteryAction.LAND, RTL, True, LAND, "Failsafe: landing (battery)"),
    (Failsafe.BATTERY_CRITICAL, LowBatteryAction.RETURN_THEN_LAND, RTL, True, LAND, "Failsafe: landing (battery)"),
    (Failsafe.GEOFENCE, GeofenceAction.NONE, MISSION, True, None, ""),
    (Failsafe.GEOFENCE, GeofenceAction.WARN, MISSION, True, None, ""),
    (Failsafe.GEOFENCE, GeofenceAction.HOLD, MISSION, True, HOLD, ""),
    (Failsafe.GEOFENCE, GeofenceAction.RETURN, MISSION, True, RTL, "Failsafe: returning (geofence)"),
    (Failsafe.GEOFENCE, GeofenceAction.RETURN, LAND, True, None, ""),
    (Failsafe.GEOFENCE, GeofenceAction.TERMINATE, MISSION, True, None, ""),
    (Failsafe.GEOFENCE, GeofenceAction.LAND, MISSION, True, LAND, "Failsafe: landing (geofence)"),
    (Failsafe.MOTOR_FAILURE, MotorFailureAction.NONE, MISSION, True, None, ""),
    (Failsafe.MOTOR_FAILURE, MotorFailureAction.HOLD, MISSION, True, HOLD, "Motor failure: holding"),
    (Failsafe.MOTOR_FAILURE, MotorFailureAction.LAND, MISSION, True, LAND, "Motor failure: landing"),
    (Failsafe.MOTOR_FAILURE, MotorFailureAction.RETURN, MISSION, False, RTL, "Motor failure: returning"),
    (Failsafe.MOTOR_FAILURE, MotorFailureAction.TERMINATE, MISSION, True, None, ""),
]


@pytest.mark.parametrize("failsafe, action, mode, gps, expected, text", ROWS)
def test_the_failsafe_table(failsafe, action, mode, gps, expected, text):
    r = reaction(failsafe, int(action), mode, gps)
    if expected is None:
        assert r is None
    else:
        assert r is not None and (r.mode, r.text) == (expected, text)


@pytest.mark.parametrize("failsafe", list(Failsafe))
def test_every_value_of_an_action_parameter_has_an_answer(failsafe):
    name = PARAM[failsafe]
    values = [0] if name is None else range(int(DEFS[name].lo), int(DEFS[name].hi) + 1)
    for value in values:
        for mode in FlightMode:
            for gps in (True, False):
                r = reaction(failsafe, value, mode, gps)
                assert r is None or r.mode in (HOLD, RTL, LAND)
    assert set(TABLE[failsafe]) <= set(values)


# --- the commander on a point mass ---------------------------------------------------


def flying(params: dict | None = None) -> PointMass:
    pm = PointMass({"RTL_RETURN_ALT": 15.0, **(params or {})})
    pm.hover(10.0)
    return pm


def test_gcs_link_loss_returns_once_per_loss():
    pm = flying()
    pm.ap.gcs_lost = True
    pm.step()
    assert pm.ap.mode == "RTL" and texts(pm.status)[-2:] == [
        "Connection to ground station lost",
        "Failsafe: returning to launch",
    ]
    assert pm.ap.set_mode("HOLD")[0]
    pm.step(1.0)
    assert pm.ap.mode == "HOLD"  # the same loss does not fire again
    pm.ap.gcs_lost = False
    pm.step()
    pm.ap.gcs_lost = True
    pm.step()
    assert pm.ap.mode == "RTL"  # a new loss does


def test_low_battery_returns_then_critical_battery_lands():
    pm = flying()  # COM_LOW_BAT_ACT 3: return at low, land at critical
    pm.battery.remaining = 0.12
    pm.step()
    assert pm.ap.mode == "RTL" and pm.status.battery_level is BatteryWarning.LOW
    assert "Low battery level (12%)" in texts(pm.status)
    pm.battery.remaining = 0.06
    pm.step()
    assert pm.ap.mode == "LAND" and pm.status.battery_level is BatteryWarning.CRITICAL
    assert "Critical battery level (6%)" in texts(pm.status)


def test_the_geofence_distance_returns_home_and_is_reported():
    pm = flying({"GF_MAX_HOR_DIST": 30.0})
    assert pm.ap.reposition(*geo(40.0, 0.0, 10.0), 8.0, float("nan"))[0]
    assert pm.run_until(lambda: pm.status.fence_breached, 20)
    assert pm.ap.mode == "RTL" and "Geofence breached" in texts(pm.status)


def test_gps_loss_lands_once():
    pm = flying()
    pm.est.gps_ok = False
    pm.step()
    assert pm.ap.mode == "LAND" and "GPS lost: descending to land" in texts(pm.status)
    assert pm.status.setpoint.position is None  # dead reckoning: zero velocity


@pytest.mark.parametrize("action, mode", [(0, "HOLD"), (1, "HOLD"), (2, "LAND"), (3, "RTL")])
def test_a_failed_motor_reacts_as_com_act_fail_act_says(action, mode):
    pm = flying({"COM_ACT_FAIL_ACT": action})
    pm.ap.motor_failed(2)
    pm.ap.motor_failed(2)  # told again: nothing new
    assert pm.ap.mode == mode and texts(pm.status).count("Motor 3 failure detected") == 1
    assert pm.ap.arming_check() == "motor failure"


def test_nothing_fires_on_the_ground():
    pm = PointMass()
    assert pm.ap.arm()[0]
    pm.ap.gcs_lost = True
    pm.battery.remaining = 0.1
    pm.est.gps_ok = False
    pm.step(1.0)
    assert pm.ap.mode == "HOLD" and texts(pm.status) == ["Armed by external command"]
    assert pm.status.battery_level is BatteryWarning.NONE


def test_arming_checks_say_why():
    pm = PointMass()
    pm.est.gps_ok = False
    assert pm.ap.arm() == (False, "no GPS position estimate")
    assert texts(pm.status) == ["Arming denied: no GPS position estimate"]
    pm.est.gps_ok = True
    pm.battery.remaining = 0.05
    assert pm.ap.arming_check() == "battery critically low"
    pm.battery.remaining = 1.0
    assert pm.ap.set_mode("OFFBOARD") == (False, "no offboard setpoint stream")
    assert pm.ap.set_mode("MISSION") == (False, "no mission")
    assert pm.ap.set_mode("ACRO") == (False, "unsupported mode")
    assert pm.ap.set_mode("LAND") == (True, "") and pm.ap.mode == "HOLD"  # disarmed: nothing to land
    pm.ap.offboard_setpoint((0.0, 0.0, -5.0))
    assert pm.ap.set_mode("OFFBOARD") == (True, "") and pm.ap.arming_check() == ""
    assert pm.ap.arm() == (True, "")


# --- geofence -----------------------------------------------------------------------


def test_an_uploaded_fence_of_an_inclusion_circle_and_an_exclusion_polygon():
    fence = Geofence(Params(), HOME)
    circle = item(0, 5003, 0.0, 0.0, p1=50.0, mission_type=1)
    square = [
        item(i, 5002, n, e, p1=4, mission_type=1) for i, (n, e) in enumerate([(10, 10), (10, 20), (20, 20), (20, 10)])
    ]
    fence.set_fence([circle, *square])
    home = (0.0, 0.0, 0.0)
    assert not fence.breached([30.0, 0.0, -10.0], home)
    assert fence.breached([60.0, 0.0, -10.0], home)  # outside the circle
    assert fence.breached([15.0, 15.0, -10.0], home)  # inside the excluded square
    fence.set_fence([])
    assert not fence.breached([60.0, 0.0, -10.0], home)


def test_the_fence_height_counts_from_home():
    fence = Geofence(Params({"GF_MAX_VER_DIST": 20.0}), HOME)
    assert not fence.breached([0.0, 0.0, -22.0], (0.0, 0.0, -5.0))
    assert fence.breached([0.0, 0.0, -26.0], (0.0, 0.0, -5.0))


# --- land detector ------------------------------------------------------------------


def test_the_land_detector_takes_off_lands_and_disarms():
    det = LandDetector(Params({"COM_DISARM_LAND": 2.0}))
    st = VehicleStatus(home=HOME, armed=True, motors=Motors.FLY)
    assert det.update(st, 0.0, 0.3, -0.1, 1.0, False) is None and not st.in_air
    assert det.update(st, 0.02, 0.6, -0.1, 1.0, False) is None and st.in_air and st.landed_state is LandedState.IN_AIR
    st.landed_state = LandedState.LANDING
    assert det.update(st, 5.0, 0.0, 0.1, 0.5, False) is None  # landed conditions start
    assert det.update(st, 6.0, 0.0, 0.1, 0.5, False) is None  # 1 s is not yet more than 1 s
    assert det.update(st, 6.02, 0.0, 0.1, 0.5, False) is LandEvent.LANDED
    assert not st.in_air and st.landed_state is LandedState.ON_GROUND
    st.motors = Motors.IDLE
    assert det.update(st, 8.0, 0.0, 0.0, 0.0, False) is None
    assert det.update(st, 8.05, 0.0, 0.0, 0.0, False) is LandEvent.DISARM


def test_a_hovering_vehicle_is_not_landed_and_a_mission_landing_counts_as_descending():
    det = LandDetector(Params({"COM_DISARM_LAND": -1.0}))
    st = VehicleStatus(home=HOME, armed=True, in_air=True, motors=Motors.FLY, landed_state=LandedState.IN_AIR)
    for k in range(100):
        assert det.update(st, k * 0.02, 5.0, 0.0, 0.7, False) is None  # low thrust, still: not descending
    events = [det.update(st, 2.0 + k * 0.02, 0.0, 0.0, 0.7, True) for k in range(60)]
    assert events[-1] is None and LandEvent.LANDED in events
    assert all(det.update(st, 10.0 + k, 0.0, 0.0, 0.0, False) is None for k in range(30))  # never disarms at -1
